//! The interactive player (eframe + egui): transport and timeline, the 3D view drawn by the
//! shared [`Renderer`] into an offscreen target shown as an egui texture, the track list,
//! root-trajectory plots, the `--compare` overlay and error curve, and the fill panel (baselines
//! and the learned model with its sampler settings).

use crate::fill::{FillJob, FillMethod, FillProvenance, FillRequest, ModelFill, fill_masks};
use crate::render::{Renderer, Target};
use crate::scene::{Camera, CompareMode, SceneOptions, build_scene, layout, scene_bounds};
use crate::track::{Track, position_error};
use eframe::egui::{self, Color32, Pos2, Rect, Sense, Stroke, Vec2};
use eframe::{egui_wgpu, wgpu};
use mib_core::{FrameRange, MaskSidecar};
use mib_model::SamplerKind;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How the window starts.
#[derive(Debug, Clone, Default)]
pub struct ViewerOptions {
    /// Start playing.
    pub play: bool,
    /// Start at this frame.
    pub frame: usize,
    /// Camera follows the root.
    pub follow: bool,
    /// Show the reference beside instead of overlaid.
    pub side_by_side: bool,
    /// Preselected fill range (first and last frame, both included).
    pub select: Option<FrameRange>,
    /// Run this fill on the selection once the window opens.
    pub fill_on_start: Option<FillMethod>,
    /// The learned model and its initial sampler settings; `None` leaves only the baselines.
    pub model: Option<ModelFill>,
    /// Print the frame rate to stderr once a second.
    pub fps_log: bool,
    /// Show the trajectory plots.
    pub plots: bool,
    /// MSAA samples for the 3D view (1 or 4).
    pub samples: u32,
    /// Initial camera angles (target and distance are fitted to the clips).
    pub camera: Camera,
}

/// GPU state of the 3D view, created on the first frame from eframe's device.
struct ViewGpu {
    renderer: Renderer,
    target: Option<Target>,
    texture: Option<egui::TextureId>,
}

impl ViewGpu {
    /// A render target of `px` pixels, registered with egui as the viewport's texture (made
    /// again when the viewport's size changes).
    fn fit_target(&mut self, rs: &egui_wgpu::RenderState, px: [u32; 2]) {
        if self.target.as_ref().is_some_and(|t| t.size == px) {
            return;
        }
        let target = self.renderer.create_target(&rs.device, px[0], px[1]);
        let mut egui_renderer = rs.renderer.write();
        match self.texture {
            Some(id) => egui_renderer.update_egui_texture_from_wgpu_texture(
                &rs.device,
                &target.color_view,
                wgpu::FilterMode::Linear,
                id,
            ),
            None => {
                self.texture = Some(egui_renderer.register_native_texture(
                    &rs.device,
                    &target.color_view,
                    wgpu::FilterMode::Linear,
                ))
            }
        }
        self.target = Some(target);
    }
}

/// Frames-per-second measurement over one-second windows.
struct FpsMeter {
    since: Instant,
    frames: u32,
    value: f32,
    log: bool,
}

impl FpsMeter {
    fn tick(&mut self, viewport: [u32; 2], window: Vec2) {
        self.frames += 1;
        let dt = self.since.elapsed().as_secs_f32();
        if dt >= 1.0 {
            self.value = self.frames as f32 / dt;
            if self.log {
                eprintln!(
                    "fps {:.1} (window {:.0}x{:.0}, 3D view {}x{})",
                    self.value, window.x, window.y, viewport[0], viewport[1]
                );
            }
            self.frames = 0;
            self.since = Instant::now();
        }
    }
}

/// The player.
pub struct ViewerApp {
    tracks: Vec<Track>,
    active: usize,
    reference: Option<Track>,
    /// Per track: error against the reference, or why there is none.
    errors: Vec<Result<Vec<f64>, String>>,
    frame: f64,
    playing: bool,
    looping: bool,
    speed: f32,
    camera: Camera,
    follow: bool,
    fit_pending: bool,
    scene_opts: SceneOptions,
    gpu: Option<ViewGpu>,
    samples: u32,
    selection: Option<(usize, usize)>,
    drag_anchor: Option<usize>,
    method: FillMethod,
    /// The model and the sampler settings the panel edits.
    model: Option<ModelFill>,
    /// DDIM steps, remembered while DDPM is selected.
    ddim_steps: usize,
    job: Option<(FillJob, usize, std::ops::Range<usize>, FillRequest)>,
    fill_on_start: Option<FillMethod>,
    open_path: String,
    save_path: String,
    status: String,
    show_plots: bool,
    fps: FpsMeter,
}

impl ViewerApp {
    /// A player for `tracks` (possibly none) and an optional reference.
    pub fn new(tracks: Vec<Track>, reference: Option<Track>, opts: ViewerOptions) -> ViewerApp {
        let mut app = ViewerApp {
            tracks,
            active: 0,
            reference,
            errors: Vec::new(),
            frame: opts.frame as f64,
            playing: opts.play,
            looping: true,
            speed: 1.0,
            camera: opts.camera,
            follow: opts.follow,
            fit_pending: true,
            scene_opts: SceneOptions {
                compare: if opts.side_by_side {
                    CompareMode::SideBySide
                } else {
                    CompareMode::Ghost
                },
                ..SceneOptions::default()
            },
            gpu: None,
            samples: opts.samples.max(1),
            selection: opts.select.map(|r| (r.first, r.last)),
            drag_anchor: None,
            method: if opts.model.is_some() {
                FillMethod::Model
            } else {
                FillMethod::Interpolation
            },
            ddim_steps: match opts.model.as_ref().map(|m| m.sampler) {
                Some(SamplerKind::Ddim { steps }) => steps,
                _ => mib_model::DEFAULT_DDIM_STEPS,
            },
            model: opts.model,
            job: None,
            fill_on_start: opts.fill_on_start,
            open_path: String::new(),
            save_path: String::new(),
            status: String::from("Drop BVH files here, or type a path above."),
            show_plots: opts.plots,
            fps: FpsMeter {
                since: Instant::now(),
                frames: 0,
                value: 0.0,
                log: opts.fps_log,
            },
        };
        app.after_tracks_changed();
        app
    }

    fn frames(&self) -> usize {
        self.tracks
            .iter()
            .chain(self.reference.as_ref())
            .map(Track::frames)
            .max()
            .unwrap_or(1)
    }

    fn current(&self) -> usize {
        (self.frame.max(0.0) as usize).min(self.frames() - 1)
    }

    fn frame_time(&self) -> f64 {
        self.tracks
            .get(self.active)
            .or(self.reference.as_ref())
            .map_or(1.0 / 30.0, |t| t.motion.frame_time())
    }

    fn after_tracks_changed(&mut self) {
        self.active = self.active.min(self.tracks.len().saturating_sub(1));
        self.errors = match &self.reference {
            Some(r) => self
                .tracks
                .iter()
                .map(|t| position_error(t, r).map_err(|e| e.to_string()))
                .collect(),
            None => self
                .tracks
                .iter()
                .map(|_| Err("no reference".to_string()))
                .collect(),
        };
        if let Some(t) = self.tracks.get(self.active) {
            self.save_path = default_save_path(t);
        }
        self.fit_pending = true;
    }

    fn open(&mut self, path: &Path) {
        match Track::load(path, None) {
            Ok(t) => {
                self.status = format!(
                    "opened {} ({} frames, {} joints, {} generated)",
                    t.name,
                    t.frames(),
                    t.skeleton.len(),
                    t.known.generated_count()
                );
                self.tracks.push(t);
                self.active = self.tracks.len() - 1;
                self.after_tracks_changed();
            }
            Err(e) => self.status = format!("cannot open: {e}"),
        }
    }

    fn start_fill(&mut self, ctx: &egui::Context) {
        let Some(track) = self.tracks.get(self.active) else {
            self.status = "load a clip first".into();
            return;
        };
        let Some((a, b)) = self.selection else {
            self.status =
                "select a frame range on the timeline first (shift-drag or right-drag)".into();
            return;
        };
        let range = a..b + 1;
        let (input, _) = match fill_masks(&track.known, range.clone()) {
            Ok(m) => m,
            Err(e) => {
                self.status = e.to_string();
                return;
            }
        };
        let request = FillRequest {
            method: self.method,
            model: (self.method == FillMethod::Model)
                .then(|| self.model.clone())
                .flatten(),
        };
        // A clip the model was not trained for is refused here, before any work starts.
        if let Err(e) = request.check(&track.skeleton, &track.motion, &input) {
            self.status = format!("cannot fill {}: {e}", track.name);
            return;
        }
        let ctx = ctx.clone();
        let label = format!(
            "{} {}",
            self.method.name(),
            FrameRange { first: a, last: b }
        );
        match FillJob::spawn(
            request.clone(),
            track.skeleton.clone(),
            track.motion.clone(),
            input,
            label,
            move || ctx.request_repaint(),
        ) {
            Ok(job) => self.job = Some((job, self.active, range, request)),
            Err(e) => self.status = e.to_string(),
        }
    }

    fn poll_fill(&mut self) {
        let Some((job, index, range, request)) = &self.job else {
            return;
        };
        let Some(result) = job.try_take() else { return };
        let (index, range, request) = (*index, range.clone(), request.clone());
        let method = request.method;
        self.job = None;
        let Some(src) = self.tracks.get(index) else {
            return;
        };
        let outcome = result.map_err(|e| e.to_string()).and_then(|motion| {
            let (_, known) = fill_masks(&src.known, range.clone()).map_err(|e| e.to_string())?;
            let shown = FrameRange::from_range(range.clone()).map(|r| r.to_string());
            let name = format!(
                "{} [{} {}]",
                src.name,
                method.name(),
                shown.unwrap_or_default()
            );
            src.with_motion(name, motion, known)
                .map_err(|e| e.to_string())
        });
        match outcome {
            Ok(mut t) => {
                t.path = src.path.clone();
                let model = request.model.as_ref().map(ModelFill::provenance);
                self.status = match &model {
                    Some(m) => format!(
                        "filled {} frames with the {} model ({} {} steps, seed {})",
                        range.len(),
                        m.model,
                        m.sampler,
                        m.steps,
                        m.seed
                    ),
                    None => format!("filled {} frames with {}", range.len(), method.name()),
                };
                t.fill = Some(FillProvenance {
                    method: method.name().into(),
                    model,
                });
                self.tracks.push(t);
                self.active = self.tracks.len() - 1;
                self.after_tracks_changed();
                self.frame = range.start as f64;
            }
            Err(e) => self.status = format!("fill failed: {e}"),
        }
    }

    fn save_active(&mut self) {
        let Some(t) = self.tracks.get(self.active) else {
            return;
        };
        let path = PathBuf::from(self.save_path.trim());
        if path.as_os_str().is_empty() {
            self.status = "enter a file name to save to".into();
            return;
        }
        let result = mib_core::save_bvh(&path, &t.skeleton, &t.motion, t.source.as_ref())
            .map_err(crate::Error::from)
            .and_then(|()| {
                let input = t
                    .path
                    .as_ref()
                    .and_then(|p| p.file_name())
                    .map(|n| n.to_string_lossy().into_owned());
                let (method, model) = match &t.fill {
                    Some(made) => (made.method.clone(), made.model.clone()),
                    // A clip loaded with its own sidecar: the method that made it is not known
                    // here.
                    None if t.known.generated_count() == 0 => ("none".to_string(), None),
                    None => ("unknown".to_string(), None),
                };
                MaskSidecar::new(&t.known, input.unwrap_or_default(), method, model)
                    .write_beside(&path)
                    .map_err(crate::Error::from)
            });
        self.status = match result {
            Ok(m) => format!("saved {} and {}", path.display(), m.display()),
            Err(e) => format!("save failed: {e}"),
        };
    }

    fn advance(&mut self, ctx: &egui::Context) {
        if !self.playing {
            return;
        }
        let dt = f64::from(ctx.input(|i| i.unstable_dt).min(0.1));
        let n = self.frames() as f64;
        self.frame += dt / self.frame_time() * f64::from(self.speed);
        if self.frame >= n {
            if self.looping {
                self.frame %= n;
            } else {
                self.frame = n - 1.0;
                self.playing = false;
            }
        }
        ctx.request_repaint();
    }

    fn keyboard(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let last = (self.frames() - 1) as f64;
        ctx.input(|i| {
            if i.key_pressed(egui::Key::Space) {
                self.playing = !self.playing;
            }
            if i.key_pressed(egui::Key::ArrowRight) {
                self.playing = false;
                self.frame = (self.frame.floor() + 1.0).min(last);
            }
            if i.key_pressed(egui::Key::ArrowLeft) {
                self.playing = false;
                self.frame = (self.frame.floor() - 1.0).max(0.0);
            }
            if i.key_pressed(egui::Key::Home) {
                self.frame = 0.0;
            }
            if i.key_pressed(egui::Key::End) {
                self.frame = last;
            }
        });
    }

    fn top_bar(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            ui.label("Open BVH:");
            let edit = ui.add(
                egui::TextEdit::singleline(&mut self.open_path)
                    .desired_width(320.0)
                    .hint_text("path/to/clip.bvh"),
            );
            let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            if ui.button("Open").clicked() || enter {
                let p = PathBuf::from(self.open_path.trim());
                self.open(&p);
            }
            ui.separator();
            ui.checkbox(&mut self.follow, "Follow root");
            if ui.checkbox(&mut self.scene_opts.grid, "Grid").changed() {
                self.fit_pending = false;
            }
            if ui
                .checkbox(&mut self.scene_opts.spread, "Side by side tracks")
                .changed()
            {
                self.fit_pending = true;
            }
            if self.reference.is_some() {
                ui.separator();
                ui.label("Reference:");
                let before = self.scene_opts.compare;
                ui.selectable_value(&mut self.scene_opts.compare, CompareMode::Ghost, "ghost");
                ui.selectable_value(
                    &mut self.scene_opts.compare,
                    CompareMode::SideBySide,
                    "beside",
                );
                if before != self.scene_opts.compare {
                    self.fit_pending = true;
                }
            }
            ui.separator();
            ui.toggle_value(&mut self.show_plots, "Trajectory plots");
            if ui.button("Fit view").clicked() {
                self.fit_pending = true;
            }
        });
    }

    fn side_panel(&mut self, ui: &mut egui::Ui) {
        ui.heading("Clips");
        let mut remove = None;
        let mut make_reference = None;
        for (i, t) in self.tracks.iter().enumerate() {
            ui.horizontal(|ui| {
                if ui.selectable_label(i == self.active, &t.name).clicked() {
                    self.active = i;
                    self.save_path = default_save_path(t);
                }
                if ui
                    .small_button("ref")
                    .on_hover_text("use as the --compare reference")
                    .clicked()
                {
                    make_reference = Some(i);
                }
                if ui.small_button("x").on_hover_text("close").clicked() {
                    remove = Some(i);
                }
            });
            let gen_ = t.known.generated_count();
            let mut line = format!(
                "{} frames · {} joints · {gen_} generated",
                t.frames(),
                t.skeleton.len()
            );
            match &self.errors.get(i) {
                Some(Ok(e)) if !e.is_empty() => {
                    let mean = e.iter().sum::<f64>() / e.len() as f64;
                    line.push_str(&format!(" · err {mean:.2}"));
                }
                Some(Err(msg)) if self.reference.is_some() => line.push_str(&format!(" · {msg}")),
                _ => {}
            }
            ui.small(line);
        }
        if let Some(r) = &self.reference {
            ui.horizontal(|ui| {
                ui.colored_label(
                    rgb(self.scene_opts.palette.reference),
                    format!("reference: {}", r.name),
                );
                if ui.small_button("x").clicked() {
                    remove = Some(usize::MAX);
                }
            });
        }
        if let Some(i) = make_reference {
            let t = self.tracks.remove(i);
            if let Some(old) = self.reference.replace(t) {
                self.tracks.push(old);
            }
            self.after_tracks_changed();
        }
        if let Some(i) = remove {
            if i == usize::MAX {
                self.reference = None;
            } else {
                self.tracks.remove(i);
            }
            self.after_tracks_changed();
        }
        ui.separator();
        self.fill_panel(ui);
        ui.separator();
        ui.small(&self.status);
    }

    fn fill_panel(&mut self, ui: &mut egui::Ui) {
        ui.heading("Fill");
        let n = self.frames();
        let (mut a, mut b) = self.selection.unwrap_or((0, 0));
        ui.horizontal(|ui| {
            ui.label("frames");
            let ca = ui.add(egui::DragValue::new(&mut a).range(0..=n - 1));
            ui.label("to");
            let cb = ui.add(egui::DragValue::new(&mut b).range(0..=n - 1));
            if ca.changed() || cb.changed() {
                self.selection = Some((a.min(b), a.max(b)));
            }
        });
        ui.small("Select on the timeline with shift-drag or right-drag.");
        let has_model = self.model.is_some();
        ui.horizontal(|ui| {
            ui.label("method");
            egui::ComboBox::from_id_salt("fill method")
                .selected_text(self.method.name())
                .show_ui(ui, |ui| {
                    for m in FillMethod::ALL {
                        let enabled = m != FillMethod::Model || has_model;
                        ui.add_enabled_ui(enabled, |ui| {
                            ui.selectable_value(&mut self.method, m, m.name())
                                .on_disabled_hover_text("no model loaded (see --model)");
                        });
                    }
                });
        });
        if self.method == FillMethod::Model {
            self.model_settings(ui);
        }
        let running = self.job.is_some();
        let can_fill = !running && self.selection.is_some() && !self.tracks.is_empty();
        if ui
            .add_enabled(can_fill, egui::Button::new("Fill"))
            .clicked()
        {
            let ctx = ui.ctx().clone();
            self.start_fill(&ctx);
        }
        if let Some((job, ..)) = &self.job {
            let p = job.progress();
            let text = match p.describe() {
                Some(d) => format!("{} · {d}", job.label),
                None => job.label.clone(),
            };
            ui.add(egui::ProgressBar::new(p.fraction).text(text));
        }
        ui.add_space(6.0);
        ui.label("Save active clip as BVH (+ .mask.json):");
        ui.add(egui::TextEdit::singleline(&mut self.save_path).desired_width(f32::INFINITY));
        if ui
            .add_enabled(!self.tracks.is_empty(), egui::Button::new("Save"))
            .clicked()
        {
            self.save_active();
        }
    }

    /// Sampler, steps and seed of the model, and what the model is.
    fn model_settings(&mut self, ui: &mut egui::Ui) {
        let frame_time = self.tracks.get(self.active).map(|t| t.motion.frame_time());
        let Some(m) = self.model.as_mut() else {
            ui.small("no model loaded");
            return;
        };
        let schedule = m.model.meta().schedule.steps.max(1);
        ui.horizontal(|ui| {
            ui.label("sampler");
            let mut ddim = matches!(m.sampler, SamplerKind::Ddim { .. });
            ui.selectable_value(&mut ddim, true, "DDIM");
            ui.selectable_value(&mut ddim, false, "DDPM")
                .on_hover_text(format!("all {schedule} steps of the schedule (slow)"));
            if ddim {
                ui.add(
                    egui::DragValue::new(&mut self.ddim_steps)
                        .range(1..=schedule)
                        .suffix(" steps"),
                );
                m.sampler = SamplerKind::Ddim {
                    steps: self.ddim_steps,
                };
            } else {
                m.sampler = SamplerKind::Ddpm;
                ui.label(format!("{schedule} steps"));
            }
        });
        ui.horizontal(|ui| {
            ui.label("seed");
            ui.add(egui::DragValue::new(&mut m.seed));
        });
        // The longest gap in the active clip's frames (its rate may not be the model's).
        let limit = m.model.gap_limit(frame_time.unwrap_or(1.0 / 30.0));
        ui.small(format!(
            "model: {} · window {} · trained for gaps up to {:.2} s ({} frames here; longer \
             ones are filled in pieces)",
            m.name,
            m.model.window(),
            limit.seconds,
            limit.frames
        ));
    }

    fn transport(&mut self, ui: &mut egui::Ui) {
        let n = self.frames();
        ui.horizontal(|ui| {
            if ui
                .button("|<")
                .on_hover_text("first frame (Home)")
                .clicked()
            {
                self.frame = 0.0;
            }
            if ui.button("<").on_hover_text("step back (←)").clicked() {
                self.playing = false;
                self.frame = (self.frame.floor() - 1.0).max(0.0);
            }
            let label = if self.playing { "Pause" } else { "Play" };
            if ui.button(label).on_hover_text("Space").clicked() {
                self.playing = !self.playing;
            }
            if ui.button(">").on_hover_text("step forward (→)").clicked() {
                self.playing = false;
                self.frame = (self.frame.floor() + 1.0).min((n - 1) as f64);
            }
            if ui.button(">|").on_hover_text("last frame (End)").clicked() {
                self.frame = (n - 1) as f64;
            }
            ui.checkbox(&mut self.looping, "loop");
            ui.add(
                egui::Slider::new(&mut self.speed, 0.05..=4.0)
                    .logarithmic(true)
                    .text("speed"),
            );
            let mut f = self.current();
            if ui
                .add(
                    egui::DragValue::new(&mut f)
                        .range(0..=n - 1)
                        .prefix("frame "),
                )
                .changed()
            {
                self.frame = f as f64;
            }
            ui.label(format!(
                "/ {}  ·  {:.2} s",
                n - 1,
                f as f64 * self.frame_time()
            ));
            let generated = self
                .tracks
                .get(self.active)
                .is_some_and(|t| t.is_generated(f));
            if generated {
                ui.colored_label(rgb(self.scene_opts.palette.generated), "generated");
            } else {
                ui.colored_label(rgb(self.scene_opts.palette.kept), "kept");
            }
        });
    }

    /// The active track's position error against the reference over the timeline, between
    /// heights `span`, with its value at the current frame; the rectangle of that label.
    fn error_curve(
        &self,
        painter: &egui::Painter,
        err: &[f64],
        rect: Rect,
        span: std::ops::RangeInclusive<f32>,
        x_of: &dyn Fn(f64) -> f32,
    ) -> Rect {
        let (top, bottom) = (*span.start(), *span.end());
        let max = err.iter().cloned().fold(0.0, f64::max).max(1e-9);
        let pts: Vec<Pos2> = err
            .iter()
            .enumerate()
            .map(|(f, e)| Pos2::new(x_of(f as f64), bottom - (e / max) as f32 * (bottom - top)))
            .collect();
        painter.add(egui::Shape::line(
            pts,
            Stroke::new(1.5, Color32::from_rgb(235, 90, 80)),
        ));
        let here = err.get(self.current()).copied().unwrap_or(0.0);
        painter.text(
            Pos2::new(rect.right() - 4.0, rect.top() + 1.0),
            egui::Align2::RIGHT_TOP,
            format!("position error {here:.2} (max {max:.2})"),
            egui::FontId::proportional(11.0),
            Color32::from_rgb(235, 120, 110),
        )
    }

    fn timeline(&mut self, ui: &mut egui::Ui) {
        let n = self.frames();
        let height = if self.reference.is_some() { 64.0 } else { 40.0 };
        let (rect, resp) = ui.allocate_exact_size(
            Vec2::new(ui.available_width(), height),
            Sense::click_and_drag(),
        );
        let painter = ui.painter_at(rect);
        let pal = self.scene_opts.palette;
        let x_of = |f: f64| rect.left() + (f as f32 + 0.5) / n as f32 * rect.width();
        let frame_at = |x: f32| {
            (((x - rect.left()) / rect.width() * n as f32)
                .floor()
                .max(0.0) as usize)
                .min(n - 1)
        };
        let band = Rect::from_min_max(Pos2::new(rect.left(), rect.bottom() - 16.0), rect.max);
        painter.rect_filled(rect, 3.0, Color32::from_gray(24));
        painter.rect_filled(band, 2.0, rgb(pal.kept).gamma_multiply(0.8));
        if let Some(t) = self.tracks.get(self.active) {
            for g in t.known.gaps() {
                let r = Rect::from_x_y_ranges(
                    x_of(g.start as f64 - 0.5)..=x_of(g.end as f64 - 0.5),
                    band.top()..=band.bottom(),
                );
                painter.rect_filled(r, 0.0, rgb(pal.generated));
            }
        }
        // The error's label first: a frame label under it is left out.
        let mut label = None;
        if let Some(Ok(err)) = self.errors.get(self.active)
            && !err.is_empty()
        {
            let top = rect.top() + 12.0;
            let bottom = band.top() - 6.0;
            label = Some(self.error_curve(&painter, err, rect, top..=bottom, &x_of));
        }
        // Ticks every 10 frames, labels every 50 (or every second for short clips).
        let step = if n > 300 { 50 } else { 10 };
        for f in (0..n).step_by(step) {
            let x = x_of(f as f64);
            painter.line_segment(
                [Pos2::new(x, band.top() - 4.0), Pos2::new(x, band.top())],
                Stroke::new(1.0, Color32::GRAY),
            );
            if f % (step * 5) == 0 {
                let text = painter.layout_no_wrap(
                    f.to_string(),
                    egui::FontId::monospace(10.0),
                    Color32::GRAY,
                );
                let at = Pos2::new(x + 2.0, rect.top() + 1.0);
                let tick_rect = Rect::from_min_size(at, text.size());
                if !label.is_some_and(|l: Rect| l.expand(4.0).intersects(tick_rect)) {
                    painter.galley(at, text, Color32::GRAY);
                }
            }
        }
        if let Some((a, b)) = self.selection {
            let r = Rect::from_x_y_ranges(
                x_of(a as f64 - 0.5)..=x_of(b as f64 + 0.5),
                rect.top()..=rect.bottom(),
            );
            painter.rect_filled(r, 0.0, Color32::from_white_alpha(40));
            painter.rect_stroke(
                r,
                0.0,
                Stroke::new(1.0, Color32::WHITE),
                egui::StrokeKind::Inside,
            );
        }
        let x = x_of(self.frame.floor());
        painter.line_segment(
            [Pos2::new(x, rect.top()), Pos2::new(x, rect.bottom())],
            Stroke::new(2.0, Color32::WHITE),
        );

        // Interaction: drag scrubs; shift-drag or right-drag selects a range.
        let selecting =
            ui.input(|i| i.modifiers.shift) || resp.dragged_by(egui::PointerButton::Secondary);
        if let Some(p) = resp.interact_pointer_pos() {
            let f = frame_at(p.x);
            if selecting {
                let anchor = *self.drag_anchor.get_or_insert(f);
                self.selection = Some((anchor.min(f), anchor.max(f)));
            } else if resp.dragged() || resp.clicked() {
                self.playing = false;
                self.frame = f as f64;
            }
        }
        if !resp.dragged() {
            self.drag_anchor = None;
        }
        if resp.double_clicked() {
            self.selection = None;
        }
    }

    fn plots(&self, ui: &mut egui::Ui) {
        use egui_plot::{Line, Plot, PlotPoints, Points};
        let f = self.current();
        let pal = self.scene_opts.palette;
        let all: Vec<(&Track, Color32)> = self
            .tracks
            .iter()
            .enumerate()
            .map(|(i, t)| (t, track_color(i)))
            .chain(self.reference.as_ref().map(|r| (r, rgb(pal.reference))))
            .collect();
        let half = (ui.available_height() - 40.0) / 2.0;
        for (title, (ax, ay)) in [
            ("Top view (X, Z)", (0usize, 2usize)),
            ("Side view (X, Y)", (0, 1)),
        ] {
            ui.label(title);
            let mut plot = Plot::new(title)
                .height(half.max(80.0))
                .legend(egui_plot::Legend::default());
            if ay == 2 {
                plot = plot.data_aspect(1.0);
            }
            plot.show(ui, |p| {
                for (t, color) in &all {
                    let traj = t.trajectory();
                    let pick = |v: &glam::DVec3, a: usize| v.to_array()[a];
                    let pts: PlotPoints = traj.iter().map(|v| [pick(v, ax), pick(v, ay)]).collect();
                    p.line(Line::new(t.name.clone(), pts).color(*color).width(1.5));
                    let gen_: PlotPoints = traj
                        .iter()
                        .enumerate()
                        .filter(|(k, _)| !t.known.is_known(*k))
                        .map(|(_, v)| [pick(v, ax), pick(v, ay)])
                        .collect();
                    p.points(
                        Points::new(format!("{} generated", t.name), gen_)
                            .color(rgb(pal.generated))
                            .radius(2.0),
                    );
                    let now = traj[f.min(traj.len() - 1)];
                    p.points(
                        Points::new(
                            format!("{} now", t.name),
                            vec![[pick(&now, ax), pick(&now, ay)]],
                        )
                        .color(Color32::WHITE)
                        .radius(4.0),
                    );
                }
            });
        }
    }

    /// Orbit (drag), pan (right or middle drag, or shift-drag), zoom (scroll) and fit (double
    /// click) in the viewport.
    fn camera_input(&mut self, ui: &egui::Ui, resp: &egui::Response, rect: Rect) {
        if resp.dragged_by(egui::PointerButton::Primary) && !ui.input(|i| i.modifiers.shift) {
            let d = resp.drag_delta();
            self.camera.orbit(d.x * 0.01, d.y * 0.01);
        }
        if resp.dragged_by(egui::PointerButton::Secondary)
            || resp.dragged_by(egui::PointerButton::Middle)
            || (resp.dragged_by(egui::PointerButton::Primary) && ui.input(|i| i.modifiers.shift))
        {
            let d = resp.drag_delta() / rect.height();
            self.camera.pan(d.x, d.y);
            self.follow = false;
        }
        if resp.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.camera.zoom((-scroll * 0.002).exp());
            }
        }
        if resp.double_clicked() {
            self.fit_pending = true;
        }
    }

    fn viewport(&mut self, ui: &mut egui::Ui, frame: &eframe::Frame) {
        let rect = ui.available_rect_before_wrap();
        let resp = ui.allocate_rect(rect, Sense::click_and_drag());
        let ppp = ui.ctx().pixels_per_point();
        let px = [
            (rect.width() * ppp).round().max(1.0) as u32,
            (rect.height() * ppp).round().max(1.0) as u32,
        ];
        let aspect = px[0] as f32 / px[1] as f32;

        self.camera_input(ui, &resp, rect);

        self.scene_opts.ghost_on = self.active;
        let tracks: Vec<&Track> = self.tracks.iter().collect();
        let reference = self.reference.as_ref();
        if self.fit_pending && !(tracks.is_empty() && reference.is_none()) {
            self.camera
                .fit(&scene_bounds(&tracks, reference, &self.scene_opts), aspect);
            self.fit_pending = false;
        }
        let f = self.current();
        if self.follow
            && let Some(t) = tracks.get(self.active)
        {
            let (offsets, _) = layout(&tracks, reference, &self.scene_opts);
            let root = t.poses.frame_positions(f.min(t.frames() - 1))[t.trajectory_joint].as_vec3()
                + offsets[self.active];
            self.camera.target.x = root.x;
            self.camera.target.z = root.z;
        }

        let Some(rs) = frame.wgpu_render_state() else {
            ui.painter().text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "no wgpu render state",
                egui::FontId::default(),
                Color32::RED,
            );
            return;
        };
        let gpu = self.gpu.get_or_insert_with(|| ViewGpu {
            renderer: Renderer::new(&rs.device, self.samples),
            target: None,
            texture: None,
        });
        gpu.fit_target(rs, px);
        let scene = build_scene(&tracks, reference, f, &self.scene_opts);
        if let (Some(target), Some(tex)) = (&gpu.target, gpu.texture) {
            render_into(&mut gpu.renderer, rs, target, &scene, &self.camera);
            ui.painter().image(
                tex,
                rect,
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }
        let overlay = format!(
            "{:.0} fps · {}x{} · frame {f}",
            self.fps.value, px[0], px[1]
        );
        ui.painter().text(
            rect.left_top() + Vec2::new(8.0, 6.0),
            egui::Align2::LEFT_TOP,
            overlay,
            egui::FontId::monospace(12.0),
            Color32::from_gray(200),
        );
        if tracks.is_empty() && reference.is_none() {
            ui.painter().text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "drop a .bvh file here",
                egui::FontId::proportional(20.0),
                Color32::GRAY,
            );
        }
        self.fps.tick(px, ui.ctx().content_rect().size());
    }
}

fn render_into(
    renderer: &mut Renderer,
    rs: &egui_wgpu::RenderState,
    target: &Target,
    scene: &crate::scene::Scene,
    camera: &Camera,
) {
    renderer.render(&rs.device, &rs.queue, target, scene, camera);
}

/// `walk.bvh` → `walk.filled.bvh` beside it.
fn default_save_path(t: &Track) -> String {
    let base = t.path.clone().unwrap_or_else(|| PathBuf::from("clip.bvh"));
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "clip".into());
    base.with_file_name(format!("{stem}.filled.bvh"))
        .display()
        .to_string()
}

fn rgb(c: [u8; 3]) -> Color32 {
    Color32::from_rgb(c[0], c[1], c[2])
}

/// Distinct line colours for the trajectory plots.
fn track_color(i: usize) -> Color32 {
    const C: [[u8; 3]; 5] = [
        [140, 170, 220],
        [220, 200, 120],
        [200, 140, 220],
        [120, 210, 210],
        [230, 150, 150],
    ];
    rgb(C[i % C.len()])
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        for p in dropped {
            self.open(&p);
        }
        if let Some(m) = self.fill_on_start.take() {
            self.method = m;
            self.start_fill(&ctx);
        }
        self.poll_fill();
        self.keyboard(&ctx);
        self.advance(&ctx);

        egui::Panel::top("top").show(ui, |ui| self.top_bar(ui));
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.add_space(4.0);
            self.transport(ui);
            self.timeline(ui);
            ui.add_space(4.0);
        });
        egui::Panel::left("side")
            .default_size(250.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.side_panel(ui));
            });
        if self.show_plots {
            egui::Panel::right("plots")
                .default_size(320.0)
                .show(ui, |ui| self.plots(ui));
        }
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| self.viewport(ui, frame));
    }
}
