//! Pictures without a window: one frame as PNG, an animated GIF, and a contact sheet (a grid of
//! evenly spaced frames, each with a strip along its bottom edge coloured like the skeleton:
//! generated or kept). Everything is drawn by the same [`Renderer`] the window uses.

use crate::error::{Error, Result};
use crate::render::{Gpu, Renderer, Target, read_rgba};
use crate::scene::{Camera, SceneOptions, build_scene, scene_bounds};
use crate::track::{Bounds, Track};
use image::{Delay, Frame, RgbaImage, codecs::gif::GifEncoder};
use std::path::Path;

/// What the headless pictures show and how big they are.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadlessOptions {
    /// Picture (or tile) width in pixels.
    pub width: u32,
    /// Picture (or tile) height in pixels.
    pub height: u32,
    /// MSAA samples (1 or 4).
    pub samples: u32,
    /// Scene layout and colours.
    pub scene: SceneOptions,
    /// Keep the camera on the first track's root instead of framing the whole clip.
    pub follow: bool,
    /// Camera angles (the target and distance are fitted).
    pub camera: Camera,
}

impl Default for HeadlessOptions {
    fn default() -> Self {
        HeadlessOptions {
            width: 640,
            height: 480,
            samples: 4,
            scene: SceneOptions::default(),
            follow: false,
            camera: Camera::default(),
        }
    }
}

/// A headless renderer for a fixed set of tracks.
pub struct Headless<'a> {
    gpu: Gpu,
    renderer: Renderer,
    target: Target,
    tracks: Vec<&'a Track>,
    reference: Option<&'a Track>,
    opts: HeadlessOptions,
    bounds: Bounds,
}

impl<'a> Headless<'a> {
    /// Opens the GPU (see [`Gpu::headless`]) and prepares a target.
    pub fn new(
        tracks: Vec<&'a Track>,
        reference: Option<&'a Track>,
        opts: HeadlessOptions,
    ) -> Result<Self> {
        if tracks.is_empty() {
            return Err(Error::InvalidArgument(
                "nothing to render: no BVH file given".into(),
            ));
        }
        if !(1..=8192).contains(&opts.width) || !(1..=8192).contains(&opts.height) {
            return Err(Error::InvalidArgument(format!(
                "image size {}x{} outside 1..=8192",
                opts.width, opts.height
            )));
        }
        let gpu = Gpu::headless()?;
        let renderer = Renderer::new(&gpu.device, opts.samples);
        let target = renderer.create_target(&gpu.device, opts.width, opts.height);
        let bounds = scene_bounds(&tracks, reference, &opts.scene);
        Ok(Headless {
            gpu,
            renderer,
            target,
            tracks,
            reference,
            opts,
            bounds,
        })
    }

    /// The adapter in use, for messages.
    pub fn adapter(&self) -> &str {
        &self.gpu.adapter
    }

    /// The longest clip's frame count.
    pub fn frames(&self) -> usize {
        self.tracks
            .iter()
            .chain(self.reference.as_ref())
            .map(|t| t.frames())
            .max()
            .unwrap_or(0)
    }

    fn camera(&self, frame: usize) -> Camera {
        let mut cam = self.opts.camera;
        let aspect = self.opts.width as f32 / self.opts.height as f32;
        if self.opts.follow {
            let t = self.tracks[0];
            let root =
                t.poses.frame_positions(frame.min(t.frames() - 1))[t.trajectory_joint].as_vec3();
            let half = glam::Vec3::splat(t.size * 0.6);
            cam.fit(
                &Bounds {
                    min: root - half,
                    max: root + half,
                },
                aspect,
            );
        } else {
            cam.fit(&self.bounds, aspect);
        }
        cam
    }

    /// Renders `frame` to RGBA.
    pub fn render(&mut self, frame: usize) -> Result<RgbaImage> {
        let n = self.frames();
        if frame >= n {
            return Err(Error::InvalidArgument(format!(
                "frame {frame} outside the clip's {n} frames (0..{n})"
            )));
        }
        let scene = build_scene(&self.tracks, self.reference, frame, &self.opts.scene);
        let cam = self.camera(frame);
        self.renderer.render(
            &self.gpu.device,
            &self.gpu.queue,
            &self.target,
            &scene,
            &cam,
        );
        let px = read_rgba(&self.gpu.device, &self.gpu.queue, &self.target)?;
        let [w, h] = self.target.size;
        RgbaImage::from_raw(w, h, px)
            .ok_or_else(|| Error::Gpu("read-back returned a short image".into()))
    }

    /// Writes `frame` as a PNG.
    pub fn write_png(&mut self, frame: usize, path: &Path) -> Result<()> {
        let img = self.render(frame)?;
        save_png(&img, path)
    }

    /// Writes frames `range` (every `step`-th) as a looping GIF played at the clip's speed.
    pub fn write_gif(
        &mut self,
        range: std::ops::Range<usize>,
        step: usize,
        path: &Path,
    ) -> Result<usize> {
        let n = self.frames();
        if range.start >= range.end || range.end > n || step == 0 {
            return Err(Error::InvalidArgument(format!(
                "GIF frames {}..{} step {step} do not fit the clip's {n} frames",
                range.start, range.end
            )));
        }
        let frame_time = self.tracks[0].motion.frame_time();
        let delay_ms = (frame_time * step as f64 * 1000.0).round().max(10.0) as u32;
        let file = std::fs::File::create(path).map_err(|error| Error::Io {
            path: path.to_path_buf(),
            error,
        })?;
        let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 10);
        let image_err = |e: image::ImageError| Error::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        enc.set_repeat(image::codecs::gif::Repeat::Infinite)
            .map_err(image_err)?;
        let mut count = 0;
        for f in range.step_by(step) {
            let img = self.render(f)?;
            enc.encode_frame(Frame::from_parts(
                img,
                0,
                0,
                Delay::from_numer_denom_ms(delay_ms, 1),
            ))
            .map_err(image_err)?;
            count += 1;
        }
        Ok(count)
    }

    /// A grid of `tiles` evenly spaced frames, `cols` per row.
    pub fn contact_sheet(&mut self, tiles: usize, cols: usize) -> Result<RgbaImage> {
        let n = self.frames();
        let tiles = tiles.clamp(1, n);
        let cols = cols.clamp(1, tiles);
        let rows = tiles.div_ceil(cols);
        let (w, h) = (self.opts.width, self.opts.height);
        let bg = self.opts.scene.palette.background;
        let mut sheet = RgbaImage::from_pixel(
            w * cols as u32,
            h * rows as u32,
            image::Rgba([bg[0], bg[1], bg[2], 255]),
        );
        let strip = (h / 40).max(3);
        for i in 0..tiles {
            let f = if tiles == 1 {
                0
            } else {
                i * (n - 1) / (tiles - 1)
            };
            let img = self.render(f)?;
            let (x0, y0) = ((i % cols) as u32 * w, (i / cols) as u32 * h);
            image::imageops::replace(&mut sheet, &img, i64::from(x0), i64::from(y0));
            let generated = self.tracks.iter().any(|t| t.is_generated(f));
            let p = &self.opts.scene.palette;
            let c = if generated { p.generated } else { p.kept };
            for y in y0 + h - strip..y0 + h {
                for x in x0..x0 + w {
                    sheet.put_pixel(x, y, image::Rgba([c[0], c[1], c[2], 255]));
                }
            }
            // A thin separator between tiles.
            for y in y0..y0 + h {
                sheet.put_pixel(x0, y, image::Rgba([0, 0, 0, 255]));
            }
            for x in x0..x0 + w {
                sheet.put_pixel(x, y0, image::Rgba([0, 0, 0, 255]));
            }
        }
        Ok(sheet)
    }
}

/// Writes an RGBA image as PNG.
pub fn save_png(img: &RgbaImage, path: &Path) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}
