//! The GPU side, shared by the window and headless output: pipelines for lit instanced meshes
//! (octahedral bones, joint spheres) and the ground grid, an offscreen [`Target`] (colour, MSAA,
//! depth) that scenes are drawn into, a headless [`Gpu`] (no window), and read-back of a target
//! into an RGBA image. The window shows the same target as an egui texture.

use crate::error::{Error, Result};
use crate::scene::{Camera, Instance, Scene};
use eframe::wgpu;
use glam::Vec3;
use std::ops::Range;
use wgpu::util::DeviceExt as _;

/// Colour format of render targets: sRGB, so that read-back bytes are PNG-ready and egui
/// samples them like its own textures.
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// A device and queue created without a window.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name and backend, for messages.
    pub adapter: String,
}

impl Gpu {
    /// Opens the default adapter (a GPU, or Mesa's lavapipe on machines without one).
    /// `WGPU_BACKEND` and `WGPU_ADAPTER_NAME` select among several.
    pub fn headless() -> Result<Gpu> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let options = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env().unwrap_or_default(),
            ..Default::default()
        };
        let adapter = pollster::block_on(instance.request_adapter(&options))
            .map_err(|e| Error::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let name = format!("{} ({:?})", info.name, info.backend);
        let desc = wgpu::DeviceDescriptor {
            label: Some("mib-view headless"),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Gpu(format!("{name}: {e}")))?;
        Ok(Gpu {
            device,
            queue,
            adapter: name,
        })
    }
}

/// An offscreen picture: a resolved colour texture (sampled by egui, copied for read-back), an
/// MSAA colour texture when multisampling, and a depth buffer.
pub struct Target {
    /// Width and height in pixels.
    pub size: [u32; 2],
    /// The resolved colour texture.
    pub color: wgpu::Texture,
    /// View of [`Self::color`].
    pub color_view: wgpu::TextureView,
    msaa_view: Option<wgpu::TextureView>,
    depth_view: wgpu::TextureView,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light: [f32; 4],
    ground: [f32; 4],
    ground_center: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
}

/// Pipelines and buffers that draw a [`Scene`].
pub struct Renderer {
    sample_count: u32,
    solid: wgpu::RenderPipeline,
    ghost: wgpu::RenderPipeline,
    grid: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    mesh: wgpu::Buffer,
    bone_mesh: Range<u32>,
    sphere_mesh: Range<u32>,
    instances: wgpu::Buffer,
    instance_capacity: usize,
}

impl Renderer {
    /// Builds the pipelines for targets of `sample_count` samples (1 or 4).
    pub fn new(device: &wgpu::Device, sample_count: u32) -> Renderer {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("mib-view scene"),
            source: wgpu::ShaderSource::Wgsl(include_str!("scene.wgsl").into()),
        });
        let (bgl, globals, bind_group) = globals_binding(device);
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let parts = PipelineParts {
            device,
            shader: &shader,
            layout: &layout,
            multisample: wgpu::MultisampleState {
                count: sample_count,
                ..Default::default()
            },
        };
        let alpha = Some(wgpu::BlendState::ALPHA_BLENDING);
        let solid = parts.mesh("solid", None, true);
        let ghost = parts.mesh("ghost", alpha, false);
        let grid = parts.grid(alpha);

        let mut vertices = bone_mesh();
        let bone = 0..vertices.len() as u32;
        vertices.extend(sphere_mesh(8, 14));
        let sphere = bone.end..vertices.len() as u32;
        let mesh = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("meshes"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let instance_capacity = 256;
        let instances = instance_buffer(device, instance_capacity);
        Renderer {
            sample_count,
            solid,
            ghost,
            grid,
            globals,
            bind_group,
            mesh,
            bone_mesh: bone,
            sphere_mesh: sphere,
            instances,
            instance_capacity,
        }
    }

    /// A target of `width` × `height` pixels matching this renderer's sample count.
    pub fn create_target(&self, device: &wgpu::Device, width: u32, height: u32) -> Target {
        let size = wgpu::Extent3d {
            width: width.max(1),
            height: height.max(1),
            depth_or_array_layers: 1,
        };
        let texture = |label, format, samples, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = texture(
            "color",
            COLOR_FORMAT,
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let msaa_view = (self.sample_count > 1).then(|| {
            texture(
                "color msaa",
                COLOR_FORMAT,
                self.sample_count,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            )
            .create_view(&Default::default())
        });
        let depth_view = texture(
            "depth",
            DEPTH_FORMAT,
            self.sample_count,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        )
        .create_view(&Default::default());
        let color_view = color.create_view(&Default::default());
        Target {
            size: [size.width, size.height],
            color,
            color_view,
            msaa_view,
            depth_view,
        }
    }

    /// Records drawing `scene` seen by `camera` into `target` (buffers are written on `queue`
    /// now; submit `encoder` afterwards).
    pub fn draw(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        target: &Target,
        scene: &Scene,
        camera: &Camera,
    ) {
        let globals = Globals::new(scene, camera, target.size);
        queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&globals));

        let ranges = self.upload_instances(device, queue, scene);

        let [r, g, b] = scene.background.map(|c| {
            let c = f64::from(c) / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        });
        let (view, resolve) = match &target.msaa_view {
            Some(m) => (m, Some(&target.color_view)),
            None => (&target.color_view, None),
        };
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: resolve,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.set_vertex_buffer(0, self.mesh.slice(..));
        pass.set_vertex_buffer(1, self.instances.slice(..));
        pass.set_pipeline(&self.solid);
        pass.draw(self.bone_mesh.clone(), ranges[0].clone());
        pass.draw(self.sphere_mesh.clone(), ranges[1].clone());
        pass.draw(self.bone_mesh.clone(), ranges[2].clone());
        if scene.ground.is_some() {
            pass.set_pipeline(&self.grid);
            pass.draw(0..6, 0..1);
        }
        if !scene.ghost.is_empty() {
            pass.set_pipeline(&self.ghost);
            pass.draw(self.bone_mesh.clone(), ranges[3].clone());
            pass.draw(self.sphere_mesh.clone(), ranges[4].clone());
            pass.draw(self.bone_mesh.clone(), ranges[5].clone());
        }
    }

    /// Writes the scene's instances (solid bones, joints and markers, then the ghost's) into
    /// the instance buffer, growing it as needed; the instance range of each list.
    fn upload_instances(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
    ) -> Vec<Range<u32>> {
        let lists = [
            &scene.solid.bones,
            &scene.solid.joints,
            &scene.solid.markers,
            &scene.ghost.bones,
            &scene.ghost.joints,
            &scene.ghost.markers,
        ];
        let total: usize = lists.iter().map(|l| l.len()).sum();
        if total > self.instance_capacity {
            self.instance_capacity = total.next_power_of_two();
            self.instances = instance_buffer(device, self.instance_capacity);
        }
        let mut ranges = Vec::with_capacity(lists.len());
        let mut at = 0u32;
        for l in lists {
            if !l.is_empty() {
                queue.write_buffer(
                    &self.instances,
                    u64::from(at) * size_of::<Instance>() as u64,
                    bytemuck::cast_slice(l),
                );
            }
            ranges.push(at..at + l.len() as u32);
            at += l.len() as u32;
        }

        ranges
    }

    /// Draws `scene` into `target` and submits at once.
    pub fn render(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        target: &Target,
        scene: &Scene,
        camera: &Camera,
    ) {
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("scene"),
        });
        self.draw(device, queue, &mut encoder, target, scene, camera);
        queue.submit([encoder.finish()]);
    }
}

impl Globals {
    /// The uniforms of one frame: the camera's view and projection for a target of `size`
    /// pixels, a light from above behind the camera's right shoulder, and the floor grid.
    fn new(scene: &Scene, camera: &Camera, size: [u32; 2]) -> Globals {
        let aspect = size[0] as f32 / size[1] as f32;
        let eye = camera.eye();
        // Light from above, behind the camera's right shoulder.
        let to_eye = (eye - camera.target).normalize_or(Vec3::Z);
        let right = to_eye.cross(Vec3::Y).normalize_or(Vec3::X);
        let light = (to_eye * 0.6 - right * 0.4 + Vec3::Y * 1.2).normalize();
        let ground = scene.ground.unwrap_or(crate::scene::Ground {
            y: 0.0,
            spacing: 1.0,
            center: [0.0; 2],
            extent: 1.0,
        });
        Globals {
            view_proj: camera.view_proj(aspect).to_cols_array_2d(),
            eye: eye.extend(1.0).to_array(),
            light: light.extend(0.0).to_array(),
            ground: [ground.y, ground.spacing, ground.extent, 0.0],
            ground_center: [ground.center[0], ground.center[1], 0.0, 0.0],
        }
    }
}

/// The scene's uniform block: its bind group layout, its buffer and the bind group of both.
fn globals_binding(
    device: &wgpu::Device,
) -> (wgpu::BindGroupLayout, wgpu::Buffer, wgpu::BindGroup) {
    let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("globals"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    });
    let globals = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("globals"),
        size: size_of::<Globals>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("globals"),
        layout: &bgl,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: globals.as_entire_binding(),
        }],
    });
    (bgl, globals, bind_group)
}

/// What every pipeline of the scene shares.
struct PipelineParts<'a> {
    device: &'a wgpu::Device,
    shader: &'a wgpu::ShaderModule,
    layout: &'a wgpu::PipelineLayout,
    multisample: wgpu::MultisampleState,
}

impl PipelineParts<'_> {
    fn depth(write: bool) -> wgpu::DepthStencilState {
        wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(write),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }
    }

    /// The instanced mesh pipeline (bones and joints), opaque or blended.
    fn mesh(
        &self,
        label: &str,
        blend: Option<wgpu::BlendState>,
        depth_write: bool,
    ) -> wgpu::RenderPipeline {
        let mesh_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let inst_attrs = wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4];
        let buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &mesh_attrs,
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Instance>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &inst_attrs,
            }),
        ];
        let cull = wgpu::PrimitiveState {
            cull_mode: Some(wgpu::Face::Back),
            ..Default::default()
        };
        self.pipeline(
            label,
            ["vs_mesh", "fs_mesh"],
            &buffers,
            cull,
            depth_write,
            blend,
        )
    }

    /// The floor grid's pipeline: a full-screen pass, blended, depth-tested but not written.
    fn grid(&self, blend: Option<wgpu::BlendState>) -> wgpu::RenderPipeline {
        let primitive = wgpu::PrimitiveState::default();
        self.pipeline("grid", ["vs_grid", "fs_grid"], &[], primitive, false, blend)
    }

    /// A pipeline of the scene's shader with its `[vertex, fragment]` entry points, drawing
    /// into the colour target with `blend`, depth-tested (and written with `depth_write`).
    fn pipeline(
        &self,
        label: &str,
        [vs, fs]: [&str; 2],
        buffers: &[Option<wgpu::VertexBufferLayout<'_>>],
        primitive: wgpu::PrimitiveState,
        depth_write: bool,
        blend: Option<wgpu::BlendState>,
    ) -> wgpu::RenderPipeline {
        let targets = [Some(wgpu::ColorTargetState {
            format: COLOR_FORMAT,
            blend,
            write_mask: wgpu::ColorWrites::ALL,
        })];
        self.device
            .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(self.layout),
                vertex: wgpu::VertexState {
                    module: self.shader,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive,
                depth_stencil: Some(Self::depth(depth_write)),
                multisample: self.multisample,
                fragment: Some(wgpu::FragmentState {
                    module: self.shader,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &targets,
                }),
                multiview_mask: None,
                cache: None,
            })
    }
}

fn instance_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("instances"),
        size: (capacity * size_of::<Instance>()) as u64,
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Appends triangle `abc` with a flat normal, wound counter-clockwise seen from outside
/// (`inside` is a point inside the closed mesh).
fn push_flat(out: &mut Vec<Vertex>, a: Vec3, b: Vec3, c: Vec3, inside: Vec3) {
    let mut n = (b - a).cross(c - a).normalize_or_zero();
    let (b, c) = if n.dot(a - inside) < 0.0 {
        n = -n;
        (c, b)
    } else {
        (b, c)
    };
    for p in [a, b, c] {
        out.push(Vertex {
            position: p.to_array(),
            normal: n.to_array(),
        });
    }
}

/// The unit bone: an octahedron from the origin to (0, 1, 0), widest (radius 1) at y = 0.2.
fn bone_mesh() -> Vec<Vertex> {
    let base = Vec3::ZERO;
    let tip = Vec3::Y;
    let ring = [
        Vec3::new(1.0, 0.2, 0.0),
        Vec3::new(0.0, 0.2, 1.0),
        Vec3::new(-1.0, 0.2, 0.0),
        Vec3::new(0.0, 0.2, -1.0),
    ];
    let inside = Vec3::new(0.0, 0.2, 0.0);
    let mut out = Vec::with_capacity(24);
    for k in 0..4 {
        let (a, b) = (ring[k], ring[(k + 1) % 4]);
        push_flat(&mut out, base, a, b, inside);
        push_flat(&mut out, tip, a, b, inside);
    }
    out
}

/// A unit UV sphere with smooth normals.
fn sphere_mesh(stacks: u32, slices: u32) -> Vec<Vertex> {
    let point = |i: u32, j: u32| {
        let theta = std::f32::consts::PI * i as f32 / stacks as f32;
        let phi = std::f32::consts::TAU * j as f32 / slices as f32;
        Vec3::new(
            theta.sin() * phi.cos(),
            theta.cos(),
            theta.sin() * phi.sin(),
        )
    };
    let mut out = Vec::new();
    let mut tri = |a: Vec3, b: Vec3, c: Vec3| {
        let n = (b - a).cross(c - a);
        let (b, c) = if n.dot(a + b + c) < 0.0 {
            (c, b)
        } else {
            (b, c)
        };
        for p in [a, b, c] {
            out.push(Vertex {
                position: p.to_array(),
                normal: p.to_array(),
            });
        }
    };
    for i in 0..stacks {
        for j in 0..slices {
            let (p00, p01, p10, p11) = (
                point(i, j),
                point(i, j + 1),
                point(i + 1, j),
                point(i + 1, j + 1),
            );
            if i != 0 {
                tri(p00, p10, p01);
            }
            if i + 1 != stacks {
                tri(p01, p10, p11);
            }
        }
    }
    out
}

/// Copies `target`'s colour texture to memory as tightly packed RGBA8 (sRGB) rows.
pub fn read_rgba(device: &wgpu::Device, queue: &wgpu::Queue, target: &Target) -> Result<Vec<u8>> {
    let [w, h] = target.size;
    let row = w * 4;
    let padded =
        row.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read-back"),
        size: u64::from(padded) * u64::from(h),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("read-back"),
    });
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture: &target.color,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    queue.submit([encoder.finish()]);
    let (tx, rx) = std::sync::mpsc::channel();
    buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        // The receiver waits below; a failed send only means it is gone.
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::Gpu(format!("waiting for read-back: {e}")))?;
    rx.recv()
        .map_err(|e| Error::Gpu(format!("read-back never completed: {e}")))?
        .map_err(|e| Error::Gpu(format!("mapping the read-back buffer: {e}")))?;
    let mut out = Vec::with_capacity((row * h) as usize);
    {
        let data = buffer
            .slice(..)
            .get_mapped_range()
            .map_err(|e| Error::Gpu(format!("read-back: {e}")))?;
        for y in 0..h as usize {
            let start = y * padded as usize;
            out.extend_from_slice(&data[start..start + row as usize]);
        }
    }
    buffer.unmap();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn meshes_face_outwards() {
        for v in bone_mesh().chunks(3) {
            let [a, b, c] = [v[0], v[1], v[2]].map(|v| Vec3::from_array(v.position));
            let n = (b - a).cross(c - a);
            assert!(n.dot(a - Vec3::new(0.0, 0.2, 0.0)) > 0.0);
        }
        let s = sphere_mesh(8, 14);
        assert_eq!(s.len() % 3, 0);
        for v in s.chunks(3) {
            let [a, b, c] = [v[0], v[1], v[2]].map(|v| Vec3::from_array(v.position));
            assert!((b - a).cross(c - a).dot(a + b + c) > 0.0);
        }
    }
}
