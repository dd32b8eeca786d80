//! Offscreen rendering through wgpu: colour, metric depth and segmentation of posed meshes, and
//! point clouds back-projected from the depth.
//!
//! A [`Geometry`] is a set of triangle meshes, each riding on one *frame* (a robot or object link,
//! or the world) and carrying a segmentation id. A [`Renderer`] uploads it once; each
//! [`Renderer::render`] takes the frames' world poses and a camera pose and returns a [`Frame`]:
//! RGB (8-bit, Lambert under a headlight), depth (f32 metres along the optical axis; 0 where
//! nothing is hit) and segmentation (u32 ids; 0 is background).
//!
//! Conventions: cameras use the OpenCV optical frame (x right, y down, z forward); pixel `(i, j)`
//! covers `u` in `[i, i + 1)`, `v` in `[j, j + 1)`, so `cx = width / 2` puts the optical axis
//! through the image centre; rows are stored top to bottom. Units are metres and radians.
//!
//! Invariants: rendering reads nothing but its inputs (no clock, no frame counter); on one
//! adapter the same inputs give the same bits. Farthest-point sampling is seeded and
//! single-threaded.

use crate::model::mesh::TriMesh;
use crate::planning::gpu::Gpu;
use nalgebra::{Isometry3, Matrix4};
use wgpu::util::DeviceExt;

pub(crate) mod clip;
pub mod image;
pub mod rig;

pub(crate) const SHADER: &str = include_str!("../../../shaders/render.wgsl");

/// Nearest and farthest distances drawn, metres.
pub(crate) const NEAR_M: f64 = 0.02;
pub(crate) const FAR_M: f64 = 50.0;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    #[error(transparent)]
    Gpu(#[from] crate::planning::gpu::GpuError),
    #[error("camera: {0}")]
    Camera(String),
    #[error("reading the image back: {0}")]
    Readback(String),
    /// The adapter cannot draw into a format the renderer needs.
    #[error("{adapter} cannot render into {format:?}")]
    Format { adapter: String, format: wgpu::TextureFormat },
    /// A rig or trajectory that cannot be rendered (a missing link, model or file).
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Video(#[from] crate::outputs::video::VideoError),
}

/// Pinhole intrinsics, pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, the optical axis through the centre, `fov_y_rad` vertical field of view.
    pub fn from_fov(width: u32, height: u32, fov_y_rad: f64) -> Intrinsics {
        let f = height as f64 / 2.0 / (fov_y_rad / 2.0).tan();
        Intrinsics { width, height, fx: f, fy: f, cx: width as f64 / 2.0, cy: height as f64 / 2.0 }
    }

    pub(crate) fn check(&self) -> Result<(), RenderError> {
        let ok = self.width > 0
            && self.height > 0
            && [self.fx, self.fy, self.cx, self.cy].iter().all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0;
        if ok {
            Ok(())
        } else {
            Err(RenderError::Camera(format!("intrinsics must be positive and finite, found {self:?}")))
        }
    }

    /// Camera-frame points to wgpu clip space (column vectors).
    pub(crate) fn projection(&self) -> Matrix4<f64> {
        let (w, h) = (self.width as f64, self.height as f64);
        let a = FAR_M / (FAR_M - NEAR_M);
        let b = -FAR_M * NEAR_M / (FAR_M - NEAR_M);
        Matrix4::new(
            2.0 * self.fx / w,
            0.0,
            2.0 * self.cx / w - 1.0,
            0.0,
            0.0,
            -2.0 * self.fy / h,
            1.0 - 2.0 * self.cy / h,
            0.0,
            0.0,
            0.0,
            a,
            b,
            0.0,
            0.0,
            1.0,
            0.0,
        )
    }
}

/// One mesh of a [`Geometry`], in its frame's coordinates.
#[derive(Clone, Debug)]
pub struct Part {
    pub frame: u32,
    pub segment: u32,
    pub mesh: TriMesh,
}

/// What a renderer draws: parts on `frames` frames.
#[derive(Clone, Debug, Default)]
pub struct Geometry {
    pub frames: usize,
    pub parts: Vec<Part>,
}

/// One rendered image set, `width * height` pixels, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// RGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis, metres; 0 where nothing was hit.
    pub depth_m: Vec<f32>,
    /// Segmentation id per pixel; 0 where nothing was hit.
    pub segment: Vec<u32>,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Vertex {
    position: [f32; 3],
    colour: [f32; 4],
    ids: [u32; 2],
}

fn mat(m: &Matrix4<f64>) -> [f32; 16] {
    let mut out = [0f32; 16];
    for (o, v) in out.iter_mut().zip(m.iter()) {
        *o = *v as f32; // nalgebra is column-major, as WGSL's mat4x4
    }
    out
}

/// Indexed vertices of `g`: one vertex per (mesh vertex, material) pair, so shared corners are
/// shaded once; normals come from the surface's screen-space derivatives (flat shading).
fn vertices(g: &Geometry) -> (Vec<Vertex>, Vec<u32>) {
    let (mut out, mut index) = (Vec::new(), Vec::new());
    for p in &g.parts {
        let m = &p.mesh;
        let mut slot: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        for (t, tri) in m.triangles.iter().enumerate() {
            let mat = m.material.get(t).copied().unwrap_or(0);
            let rgba = m.materials.get(mat as usize).copied().unwrap_or(crate::model::mesh::DEFAULT_RGBA);
            for &i in tri {
                let k = *slot.entry((i, mat)).or_insert_with(|| {
                    let v = m.vertices[i as usize];
                    out.push(Vertex {
                        position: [v.x as f32, v.y as f32, v.z as f32],
                        colour: rgba,
                        ids: [p.frame, p.segment],
                    });
                    out.len() as u32 - 1
                });
                index.push(k);
            }
        }
    }
    (out, index)
}

/// Render targets. Depth is drawn as the bits of its f32 into `R32Uint`: every backend can
/// draw into 32-bit unsigned integers, where GL and GLES cannot draw into `R32Float`; the bits
/// read back are the same either way.
const COLOUR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const SEGMENT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const ZBUFFER: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// A geometry uploaded to a device, with its render targets for one image size.
pub struct Renderer {
    gpu: Gpu,
    pipeline: wgpu::RenderPipeline,
    bind: wgpu::BindGroup,
    camera: wgpu::Buffer,
    frames: wgpu::Buffer,
    n_frames: usize,
    vertex: wgpu::Buffer,
    indices: wgpu::Buffer,
    n_indices: u32,
    targets: [wgpu::Texture; 3],
    zbuffer: wgpu::TextureView,
    readback: wgpu::Buffer,
    intr: Intrinsics,
    /// Bytes per row of each target in the readback buffer (256-aligned).
    row: u32,
}

impl Renderer {
    pub fn new(gpu: &Gpu, geometry: &Geometry, intr: Intrinsics) -> Result<Renderer, RenderError> {
        intr.check()?;
        if let Some(format) = [COLOUR, DEPTH, SEGMENT, ZBUFFER].into_iter().find(|f| !gpu.renderable(*f)) {
            return Err(RenderError::Format { adapter: gpu.adapter.clone(), format });
        }
        gpu.checked("building the renderer", || Renderer::upload(gpu, geometry, intr))?
    }

    fn upload(gpu: &Gpu, geometry: &Geometry, intr: Intrinsics) -> Result<Renderer, RenderError> {
        let d = gpu.device();
        let (verts, index) = vertices(geometry);
        let vertex = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("render vertices"),
            contents: if verts.is_empty() {
                &[0u8; std::mem::size_of::<Vertex>()]
            } else {
                bytemuck::cast_slice(&verts)
            },
            usage: wgpu::BufferUsages::VERTEX,
        });
        let indices = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("render indices"),
            contents: if index.is_empty() { &[0u8; 4] } else { bytemuck::cast_slice(&index) },
            usage: wgpu::BufferUsages::INDEX,
        });
        let n_frames = geometry.frames.max(1);
        let frames = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render frames"),
            size: (n_frames * 64) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render camera"),
            size: 128,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("render"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::VERTEX,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
            ],
        });
        let bind = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render"),
            layout: &layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: camera.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: frames.as_entire_binding() },
            ],
        });
        let pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4, 2 => Uint32x2];
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        let pipeline = d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("render"),
            layout: Some(&pl),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &attrs,
                })],
            },
            primitive: wgpu::PrimitiveState { cull_mode: None, ..Default::default() },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: ZBUFFER,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[target(COLOUR), target(DEPTH), target(SEGMENT)],
            }),
            multiview_mask: None,
            cache: None,
        });
        let size = wgpu::Extent3d { width: intr.width, height: intr.height, depth_or_array_layers: 1 };
        let tex = |format, label| {
            d.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            })
        };
        let targets = [tex(COLOUR, "colour"), tex(DEPTH, "depth"), tex(SEGMENT, "segment")];
        let zbuffer = tex(ZBUFFER, "zbuffer").create_view(&Default::default());
        let row = (intr.width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render readback"),
            size: 3 * row as u64 * intr.height as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Renderer {
            gpu: gpu.clone(),
            pipeline,
            bind,
            camera,
            frames,
            n_frames,
            vertex,
            indices,
            n_indices: index.len() as u32,
            targets,
            zbuffer,
            readback,
            intr,
            row,
        })
    }

    /// Renders with the frames at `poses` (world poses, one per frame) seen from a camera whose
    /// optical frame is at `camera` in the world.
    pub fn render(&self, poses: &[Isometry3<f64>], camera: &Isometry3<f64>) -> Result<Frame, RenderError> {
        self.gpu.checked("rendering", || self.draw(poses, camera, 3))?
    }

    /// As [`Renderer::render`], reading back only the colour (the frame's depth and segmentation
    /// are empty): the same RGB bits.
    pub fn render_rgb(&self, poses: &[Isometry3<f64>], camera: &Isometry3<f64>) -> Result<Frame, RenderError> {
        self.gpu.checked("rendering", || self.draw(poses, camera, 1))?
    }

    /// Draws and reads back the first `planes` targets (colour, depth, segmentation).
    fn draw(&self, poses: &[Isometry3<f64>], camera: &Isometry3<f64>, planes: usize) -> Result<Frame, RenderError> {
        let mut fr = vec![0f32; self.n_frames * 16];
        for (k, p) in poses.iter().take(self.n_frames).enumerate() {
            fr[k * 16..(k + 1) * 16].copy_from_slice(&mat(&p.to_homogeneous()));
        }
        self.gpu.queue().write_buffer(&self.frames, 0, bytemuck::cast_slice(&fr));
        let mut cam = [0f32; 32];
        cam[..16].copy_from_slice(&mat(&camera.inverse().to_homogeneous()));
        cam[16..].copy_from_slice(&mat(&self.intr.projection()));
        self.gpu.queue().write_buffer(&self.camera, 0, bytemuck::cast_slice(&cam));
        let views: Vec<wgpu::TextureView> = self.targets.iter().map(|t| t.create_view(&Default::default())).collect();
        let mut enc =
            self.gpu.device().create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("render") });
        {
            // White background; depth and segmentation clear to 0 (nothing hit).
            let attach = |k: usize, c: wgpu::Color| {
                Some(wgpu::RenderPassColorAttachment {
                    view: &views[k],
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Clear(c), store: wgpu::StoreOp::Store },
                })
            };
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("render"),
                color_attachments: &[
                    attach(0, wgpu::Color::WHITE),
                    attach(1, wgpu::Color::TRANSPARENT),
                    attach(2, wgpu::Color::TRANSPARENT),
                ],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.zbuffer,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind, &[]);
            pass.set_vertex_buffer(0, self.vertex.slice(..));
            pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..self.n_indices, 0, 0..1);
        }
        let (w, h) = (self.intr.width, self.intr.height);
        for (k, t) in self.targets.iter().enumerate().take(planes) {
            enc.copy_texture_to_buffer(
                t.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &self.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: k as u64 * self.row as u64 * h as u64,
                        bytes_per_row: Some(self.row),
                        rows_per_image: Some(h),
                    },
                },
                wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            );
        }
        self.gpu.queue().submit([enc.finish()]);
        let slice = self.readback.slice(..planes as u64 * self.row as u64 * h as u64);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.gpu
            .device()
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| RenderError::Readback(e.to_string()))?
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let n = (w * h) as usize;
        let mut f = Frame {
            width: w,
            height: h,
            rgb: Vec::with_capacity(n * 3),
            depth_m: Vec::with_capacity(if planes > 1 { n } else { 0 }),
            segment: Vec::with_capacity(if planes > 2 { n } else { 0 }),
        };
        {
            let data = slice.get_mapped_range().map_err(|e| RenderError::Readback(e.to_string()))?;
            let plane = |k: usize, y: usize| {
                let o = (k * h as usize + y) * self.row as usize;
                &data[o..o + 4 * w as usize]
            };
            for y in 0..h as usize {
                for px in plane(0, y).chunks_exact(4) {
                    f.rgb.extend_from_slice(&px[..3]);
                }
                if planes < 3 {
                    continue;
                }
                f.depth_m.extend(
                    plane(1, y).chunks_exact(4).map(|b| f32::from_bits(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))),
                );
                f.segment.extend(plane(2, y).chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])));
            }
        }
        self.readback.unmap();
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_puts_the_optical_axis_at_the_centre_and_keeps_depth_in_range() {
        let k = Intrinsics::from_fov(320, 240, 60f64.to_radians());
        let p = k.projection();
        let c = p * nalgebra::Vector4::new(0.0, 0.0, 2.0, 1.0);
        assert!((c.x / c.w).abs() < 1e-12 && (c.y / c.w).abs() < 1e-12);
        let z = c.z / c.w;
        assert!(z > 0.0 && z < 1.0);
        // A point below the axis (y down) lands in the lower half (negative NDC y).
        let c = p * nalgebra::Vector4::new(0.0, 0.5, 2.0, 1.0);
        assert!(c.y / c.w < 0.0);
    }
}
