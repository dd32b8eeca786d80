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

use crate::base::rng::Rng;
use crate::model::mesh::TriMesh;
use crate::planning::gpu::Gpu;
use nalgebra::{Isometry3, Matrix4, Point3, Vector3};
use wgpu::util::DeviceExt;

pub const SHADER: &str = include_str!("../../shaders/render.wgsl");

/// Nearest and farthest distances drawn, metres.
pub const NEAR_M: f64 = 0.02;
pub const FAR_M: f64 = 50.0;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    #[error(transparent)]
    Gpu(#[from] crate::planning::gpu::GpuError),
    #[error("camera: {0}")]
    Camera(String),
    #[error("reading the image back: {0}")]
    Readback(String),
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

    pub fn check(&self) -> Result<(), RenderError> {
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
    pub fn projection(&self) -> Matrix4<f64> {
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
    pub width: u32,
    pub height: u32,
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

const COLOUR: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const SEGMENT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const ZBUFFER: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// A geometry uploaded to a device, with its render targets for one image size.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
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
        let (device, queue) = (gpu.device().clone(), gpu.queue().clone());
        let d = &device;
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
            device,
            queue,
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

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intr
    }

    /// Renders with the frames at `poses` (world poses, one per frame) seen from a camera whose
    /// optical frame is at `camera` in the world.
    pub fn render(&self, poses: &[Isometry3<f64>], camera: &Isometry3<f64>) -> Result<Frame, RenderError> {
        let mut fr = vec![0f32; self.n_frames * 16];
        for (k, p) in poses.iter().take(self.n_frames).enumerate() {
            fr[k * 16..(k + 1) * 16].copy_from_slice(&mat(&p.to_homogeneous()));
        }
        self.queue.write_buffer(&self.frames, 0, bytemuck::cast_slice(&fr));
        let mut cam = [0f32; 32];
        cam[..16].copy_from_slice(&mat(&camera.inverse().to_homogeneous()));
        cam[16..].copy_from_slice(&mat(&self.intr.projection()));
        self.queue.write_buffer(&self.camera, 0, bytemuck::cast_slice(&cam));
        let views: Vec<wgpu::TextureView> = self.targets.iter().map(|t| t.create_view(&Default::default())).collect();
        let mut enc = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("render") });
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
        for (k, t) in self.targets.iter().enumerate() {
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
        self.queue.submit([enc.finish()]);
        let slice = self.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| RenderError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| RenderError::Readback(e.to_string()))?
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let n = (w * h) as usize;
        let mut f = Frame {
            width: w,
            height: h,
            rgb: Vec::with_capacity(n * 3),
            depth_m: Vec::with_capacity(n),
            segment: Vec::with_capacity(n),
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
                f.depth_m.extend(plane(1, y).chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])));
                f.segment.extend(plane(2, y).chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])));
            }
        }
        self.readback.unmap();
        Ok(f)
    }
}

/// One point of a cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// World frame, metres.
    pub world: [f32; 3],
    /// Camera (optical) frame, metres.
    pub camera: [f32; 3],
    pub rgb: [u8; 3],
    pub segment: u32,
}

/// Every pixel with depth, back-projected (pixel centres) to the camera and world frames,
/// kept if its world position is inside `crop` (`[min, max]` corners) when given.
pub fn back_project(f: &Frame, intr: &Intrinsics, camera: &Isometry3<f64>, crop: Option<&[[f64; 3]; 2]>) -> Vec<Point> {
    let mut out = Vec::new();
    for j in 0..f.height as usize {
        for i in 0..f.width as usize {
            let k = j * f.width as usize + i;
            let z = f.depth_m[k] as f64;
            if z <= 0.0 {
                continue;
            }
            let pc = Point3::new((i as f64 + 0.5 - intr.cx) * z / intr.fx, (j as f64 + 0.5 - intr.cy) * z / intr.fy, z);
            let pw = camera * pc;
            if let Some([lo, hi]) = crop
                && (0..3).any(|a| pw[a] < lo[a] || pw[a] > hi[a])
            {
                continue;
            }
            out.push(Point {
                world: [pw.x as f32, pw.y as f32, pw.z as f32],
                camera: [pc.x as f32, pc.y as f32, pc.z as f32],
                rgb: [f.rgb[3 * k], f.rgb[3 * k + 1], f.rgb[3 * k + 2]],
                segment: f.segment[k],
            });
        }
    }
    out
}

/// At most `n` points by farthest-point sampling (world frame), from a seeded start; a seeded
/// subset of at most `candidates` points is sampled first so large clouds stay cheap. Returns
/// indices into `points`, in sampling order.
pub fn farthest_points(points: &[Point], n: usize, candidates: usize, seed: u64) -> Vec<usize> {
    if points.len() <= n {
        return (0..points.len()).collect();
    }
    let mut rng = Rng::derive(seed, 0);
    let pool: Vec<usize> = if points.len() > candidates.max(n) {
        // Seeded partial Fisher-Yates, then back in index order (stable, reproducible).
        let mut idx: Vec<usize> = (0..points.len()).collect();
        let m = candidates.max(n);
        for k in 0..m {
            let last = idx.len() - 1;
            let j = k + (rng.next_f64() * (idx.len() - k) as f64) as usize;
            idx.swap(k, j.min(last));
        }
        let mut p = idx[..m].to_vec();
        p.sort_unstable();
        p
    } else {
        (0..points.len()).collect()
    };
    let pos = |k: usize| points[pool[k]].world;
    let mut dist = vec![f32::INFINITY; pool.len()];
    let mut out = Vec::with_capacity(n);
    let mut cur = (rng.next_f64() * pool.len() as f64) as usize % pool.len();
    for _ in 0..n {
        out.push(pool[cur]);
        let c = pos(cur);
        let mut best = (0usize, -1f32);
        for (k, d) in dist.iter_mut().enumerate() {
            let p = pos(k);
            let e = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
            if e < *d {
                *d = e;
            }
            if *d > best.1 {
                best = (k, *d);
            }
        }
        cur = best.0;
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Images as PNG.

/// PNG bytes of `data` (8-bit RGB when `rgb`, else 16-bit grey from `grey16`).
fn png_bytes(w: u32, h: u32, rgb: Option<&[u8]>, grey16: Option<&[u16]>) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        let bytes: Vec<u8> = match (rgb, grey16) {
            (Some(c), _) => {
                e.set_color(png::ColorType::Rgb);
                e.set_depth(png::BitDepth::Eight);
                c.to_vec()
            }
            (None, Some(g)) => {
                e.set_color(png::ColorType::Grayscale);
                e.set_depth(png::BitDepth::Sixteen);
                g.iter().flat_map(|v| v.to_be_bytes()).collect()
            }
            (None, None) => Vec::new(),
        };
        e.set_compression(png::Compression::Fast);
        let mut w = e.write_header().expect("writing to a Vec");
        w.write_image_data(&bytes).expect("writing to a Vec");
    }
    out
}

/// The depth image as 16-bit millimetres (0: no hit; saturates at 65.535 m).
pub fn depth_png(f: &Frame) -> Vec<u8> {
    let mm: Vec<u16> = f.depth_m.iter().map(|d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16).collect();
    png_bytes(f.width, f.height, None, Some(&mm))
}

pub fn rgb_png(f: &Frame) -> Vec<u8> {
    png_bytes(f.width, f.height, Some(&f.rgb), None)
}

/// The segmentation image as 16-bit ids.
pub fn segment_png(f: &Frame) -> Vec<u8> {
    let ids: Vec<u16> = f.segment.iter().map(|s| (*s).min(65535) as u16).collect();
    png_bytes(f.width, f.height, None, Some(&ids))
}

// ---------------------------------------------------------------------------------------------
// The `render` stage.

/// A ROS `camera_link` (x forward, y left, z up) to its optical frame (x right, y down, z forward).
pub fn body_to_optical() -> Isometry3<f64> {
    let r = nalgebra::Matrix3::from_columns(&[
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(1.0, 0.0, 0.0),
    ]);
    Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r)),
    )
}

/// A camera of the stage: where it is mounted and what it sees.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct CameraRecord {
    pub name: String,
    /// The AKR link it rides on (`world` for a fixed camera).
    pub link: String,
    /// Optical frame in the link's frame, `[x, y, z, qw, qx, qy, qz]`.
    pub mount: [f64; 7],
    pub intrinsics: Intrinsics,
}

/// A segmentation id and what it shows.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Segment {
    pub id: u32,
    pub name: String,
    /// `scene`, `robot` or `object`.
    pub kind: String,
}

/// `render.json` beside `render.parquet`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct RenderRecord {
    pub adapter: String,
    pub stride: u32,
    pub points: u32,
    pub cameras: Vec<CameraRecord>,
    pub segments: Vec<Segment>,
    /// Rendered frames (images per camera).
    pub frames: u64,
}

/// Columns of `render.parquet` (one row per rendered step and camera).
pub const RENDER_COLUMNS: &[crate::outputs::dataset::Column] = &[
    ("trajectory", "int32", "", "index of the trajectory in its task's trajectories.json"),
    ("frame_index", "int64", "", "step of the trajectory"),
    ("camera", "string", "", "camera name"),
    ("timestamp_s", "float64", "s", "frame_index * dt_s"),
    (
        "camera_pose",
        "fixed_size_list<float64,7>",
        "m, unit quaternion",
        "optical frame (x right, y down, z forward) in the world",
    ),
    ("rgb_png", "binary", "", "colour image, 8-bit RGB PNG"),
    ("depth_png", "binary", "mm", "depth along the optical axis, 16-bit grey PNG, 0 = no hit"),
    ("segmentation_png", "binary", "", "segment ids (render.json), 16-bit grey PNG, 0 = background"),
    ("points", "fixed_size_list<fixed_size_list<float32,3>,N>", "m", "farthest-point sample of the cloud, world frame"),
    ("points_camera", "fixed_size_list<fixed_size_list<float32,3>,N>", "m", "the same points in the optical frame"),
    ("points_rgb", "fixed_size_list<fixed_size_list<uint8,3>,N>", "", "their colours"),
    ("points_segment", "fixed_size_list<int32,N>", "", "their segment ids"),
    ("points_valid", "int32", "", "distinct points; rows with fewer than N repeat them cyclically"),
];

/// Vertex-clustering cell the renderer simplifies link meshes to, metres: a pixel of a 320 x 240
/// camera with a 1 rad field of view spans 2.3 mm at 0.5 m and 4.6 mm at 1 m. On the software
/// adapter this takes summit_franka's visuals from 206 k to about 130 k triangles.
pub const RENDER_CELL_M: f64 = 0.003;

/// The geometry of one AKR model of pipeline object `object` in one scene: scene solids (and
/// the other objects the scene places) on frame `links.len()` (the world),
/// link visuals (clustered to [`RENDER_CELL_M`]) on their links; segment ids in that order from 1.
pub fn akr_geometry(
    model: &crate::model::kinematics::Model,
    scene: &crate::world::scene::Scene,
    object: &str,
) -> Result<(Geometry, Vec<Segment>), String> {
    let links = model
        .links
        .iter()
        .map(|l| {
            let kind = if l.name.starts_with(crate::model::akr::OBJECT_PREFIX) { "object" } else { "robot" };
            Ok(RigLink {
                name: l.name.clone(),
                mesh: crate::model::object::merge(&l.name, &l.visuals).map_err(|e| e.to_string())?,
                kind,
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(rig_geometry(&links, scene, &[object.to_string()]))
}

/// A frame a render draws: its name, its merged visual mesh (if any) and its segment kind
/// (`robot` or `object`).
pub struct RigLink {
    pub name: String,
    pub mesh: Option<crate::model::mesh::TriMesh>,
    pub kind: &'static str,
}

/// The scene's solids but the placed objects named in `except` (in the world frame, the last
/// frame), then every link with a mesh on its own frame (the link's index), a segment each.
pub fn rig_geometry(
    links: &[RigLink],
    scene: &crate::world::scene::Scene,
    except: &[String],
) -> (Geometry, Vec<Segment>) {
    let world = links.len() as u32;
    let mut parts = Vec::new();
    let mut segments = Vec::new();
    for s in scene.solids_except_all(except) {
        let id = segments.len() as u32 + 1;
        segments.push(Segment { id, name: s.name.clone(), kind: "scene".into() });
        parts.push(Part { frame: world, segment: id, mesh: s.mesh.clone() });
    }
    for (li, l) in links.iter().enumerate() {
        if let Some(m) = l.mesh.as_ref().filter(|m| !m.is_empty()) {
            let id = segments.len() as u32 + 1;
            segments.push(Segment { id, name: l.name.clone(), kind: l.kind.into() });
            parts.push(Part { frame: li as u32, segment: id, mesh: m.clustered(RENDER_CELL_M) });
        }
    }
    (Geometry { frames: links.len() + 1, parts }, segments)
}

/// Candidates kept per requested point before farthest-point sampling.
pub const CANDIDATES_PER_POINT: usize = 4;

/// The `render` stage: inputs `trajectories`, `akr` and the scene (sources whose first file is
/// the scene file, or a generated scene artefact); parameters `seed`, `placement` (the task's
/// object in the scene) and `settings` ([`crate::pipeline::RenderSettings`]). A sequence's
/// render has `placements` (its steps' objects) instead of `placement`, and per step an input
/// of role `step_akr` instead of `akr` ([`render_sequence`]).
/// Device-bound; its key carries the adapter (rasterisers may differ in the last bit) and the
/// shader's digest.
#[derive(Default)]
pub struct RenderStage {
    gpu: std::sync::OnceLock<Result<Gpu, String>>,
}

impl RenderStage {
    fn gpu(&self) -> Result<&Gpu, crate::engine::stage::StageError> {
        self.gpu
            .get_or_init(|| Gpu::new(true).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| crate::engine::stage::StageError::Failed(format!("render: {e}")))
    }
}

impl crate::engine::stage::Stage for RenderStage {
    fn kind(&self) -> crate::engine::stage::StageKind {
        crate::engine::stage::StageKind::Render
    }
    fn version(&self) -> u32 {
        // 2: other placed objects are drawn; scene boxes carry their colours.
        2
    }
    fn device_bound(&self) -> bool {
        true
    }
    /// The adapter and the shader's digest: another rasteriser or an edited shader re-renders.
    fn backend(&self) -> Option<String> {
        let adapter = match self.gpu() {
            Ok(g) => g.adapter.clone(),
            Err(_) => "no adapter".into(),
        };
        Some(format!("{adapter}; render.wgsl {}", &blake3::hash(SHADER.as_bytes()).to_hex()[..16]))
    }
    fn run(
        &self,
        job: &crate::engine::stage::Job<'_>,
        out: &crate::engine::stage::OutputDir,
    ) -> Result<(), crate::engine::stage::StageError> {
        use crate::engine::stage::StageError;
        let failed = |what: &str, e: &dyn std::fmt::Display| StageError::Failed(format!("{what}: {e}"));
        let gpu = self.gpu()?;
        let seed: u64 = job.param("seed")?;
        let st: crate::pipeline::RenderSettings = job.param("settings")?;
        let one = |role: &'static str| {
            job.inputs_with_role(role)
                .next()
                .ok_or_else(|| StageError::MissingInput { input: job.id.into(), file: role.into() })
        };
        let set: crate::planning::trajopt::TrajectorySet =
            serde_json::from_slice(&one("trajectories")?.read("trajectories.json")?)
                .map_err(|e| failed("trajectories.json", &e))?;
        let scene_path = crate::world::scene::Scene::input_file(one("scene")?)?.to_path_buf();
        let (batch, rec) = match job.param_opt::<Vec<String>>("placements")? {
            // A sequence: its steps' AKRs (role `step_akr`, in order) and objects.
            Some(objects) => {
                let dirs: Vec<std::path::PathBuf> = job
                    .inputs_with_role("step_akr")
                    .map(|a| Ok(a.file("akr.json")?.parent().unwrap_or(std::path::Path::new(".")).to_path_buf()))
                    .collect::<Result<_, StageError>>()?;
                render_sequence(gpu, &st, seed, &dirs, &objects, &scene_path, &set)?
            }
            None => {
                let akr = one("akr")?;
                let akr_dir = akr.file("akr.json")?.parent().unwrap_or(std::path::Path::new(".")).to_path_buf();
                let placement: String = job.param("placement")?;
                let trajectories: Vec<Replay<'_>> =
                    set.trajectories.iter().map(|t| (t.grasp_per_sample(), t.positions.as_slice())).collect();
                render_trajectories(gpu, &st, seed, &akr_dir, &scene_path, &placement, &trajectories, set.dt_s)?
            }
        };
        let meta = vec![("automoma.columns".to_string(), crate::outputs::dataset::columns_json(RENDER_COLUMNS))];
        crate::outputs::dataset::write_parquet(&out.path("render.parquet")?, &batch, meta, 1)
            .map_err(StageError::from)?;
        out.write("render.json", serde_json::to_string_pretty(&rec).map_err(|e| failed("render.json", &e))?.as_bytes())
    }
}

/// Renders `trajectories` (the grasp held at each sample, `None` while a grasp switch has let go;
/// samples at `dt_s`) of the AKR in `akr_dir` (its `akr.json` and
/// `akr_<grasp>.urdf`) of pipeline object `object` in the scene file `scene_path`, every `settings.stride`-th sample and the
/// last, from every camera: the rows of `render.parquet` (`trajectory` indexes `trajectories`)
/// and `render.json`. Used by the stage and by `automoma render` on a finished dataset.
/// A trajectory to render: the grasp held at each sample (`None` while released) and the
/// samples.
pub type Replay<'a> = (Vec<Option<usize>>, &'a [Vec<f64>]);

#[allow(clippy::too_many_arguments)]
pub fn render_trajectories(
    gpu: &Gpu,
    st: &crate::pipeline::RenderSettings,
    seed: u64,
    akr_dir: &std::path::Path,
    scene_path: &std::path::Path,
    object: &str,
    trajectories: &[Replay<'_>],
    dt_s: f64,
) -> Result<(arrow_array::RecordBatch, RenderRecord), crate::engine::stage::StageError> {
    use crate::engine::stage::StageError;
    let failed = |what: &str, e: &dyn std::fmt::Display| StageError::Failed(format!("{what}: {e}"));
    let record_path = akr_dir.join("akr.json");
    let record: crate::model::akr::AkrRecord =
        serde_json::from_slice(&std::fs::read(&record_path).map_err(|e| StageError::io(&record_path, e))?)
            .map_err(|e| failed("akr.json", &e))?;
    let scene =
        crate::world::scene::Scene::load(scene_path).map_err(|e| failed(&scene_path.display().to_string(), &e))?;
    let models = crate::model::akr::load_models(
        akr_dir,
        trajectories.iter().flat_map(|(held, _)| held.iter().flatten().copied()),
    )
    .map_err(|e| failed("akr", &e))?;
    let first = match models.values().next() {
        Some(m) => m.clone(),
        None => crate::model::kinematics::Model::from_urdf_file(&akr_dir.join("akr_0.urdf"))
            .map_err(|e| failed("akr", &e))?,
    };
    let base_link = base_link(&first, &record).map_err(|e| failed("akr", &e))?;
    // The AKRs of one handle differ only in the grasp joint, so their link geometry is the same
    // and the per-frame poses carry the grasp.
    let (geometry, segments) = akr_geometry(&first, &scene, object).map_err(|e| failed("akr", &e))?;
    let names: Vec<String> = first.links.iter().map(|l| l.name.clone()).collect();
    let rig = Rig { names: &names, base_link: &base_link, tcp_link: &record.tcp_link, geometry, segments };
    let poses = |k: usize| {
        crate::model::akr::trajectory_poses(&models, &trajectories[k].0, trajectories[k].1)
            .map_err(|e| failed("akr", &e))
    };
    let lengths: Vec<usize> = trajectories.iter().map(|t| t.1.len()).collect();
    render_rig(gpu, st, seed, rig, &lengths, &poses, dt_s)
}

/// Renders a sequence's trajectories (`set`, the sequence's `trajectories.json`): `akr_dirs`
/// and `objects` per step (its AKR folder, its object's name in the scene), every link posed by
/// [`crate::model::akr::sequence_poses`]; the scene drawn without the sequence's objects.
pub fn render_sequence(
    gpu: &Gpu,
    st: &crate::pipeline::RenderSettings,
    seed: u64,
    akr_dirs: &[std::path::PathBuf],
    objects: &[String],
    scene_path: &std::path::Path,
    set: &crate::planning::trajopt::TrajectorySet,
) -> Result<(arrow_array::RecordBatch, RenderRecord), crate::engine::stage::StageError> {
    use crate::engine::stage::StageError;
    let failed = |what: &str, e: &dyn std::fmt::Display| StageError::Failed(format!("{what}: {e}"));
    if akr_dirs.len() != objects.len() || set.steps.len() != objects.len() {
        return Err(failed(
            "sequence",
            &format!("{} AKRs, {} objects and {} step layouts", akr_dirs.len(), objects.len(), set.steps.len()),
        ));
    }
    let scene =
        crate::world::scene::Scene::load(scene_path).map_err(|e| failed(&scene_path.display().to_string(), &e))?;
    let mut records = Vec::new();
    let mut models: Vec<std::collections::BTreeMap<usize, crate::model::kinematics::Model>> = Vec::new();
    for (k, dir) in akr_dirs.iter().enumerate() {
        let path = dir.join("akr.json");
        records.push(
            serde_json::from_slice::<crate::model::akr::AkrRecord>(
                &std::fs::read(&path).map_err(|e| StageError::io(&path, e))?,
            )
            .map_err(|e| failed("akr.json", &e))?,
        );
        // The grasps the step holds, or its first AKR to draw with when nothing was planned.
        let mut used: Vec<usize> = crate::planning::sequence::grasps_of_step(set, k).collect();
        if used.is_empty() {
            used.push(0);
        }
        models.push(crate::model::akr::load_models(dir, used).map_err(|e| failed("akr", &e))?);
    }
    let steps: Vec<(&std::collections::BTreeMap<usize, crate::model::kinematics::Model>, &str)> =
        models.iter().zip(objects).map(|(m, o)| (m, o.as_str())).collect();
    let links = crate::model::akr::sequence_links(&steps).map_err(|e| failed("akr", &e))?;
    let rig_links = links
        .iter()
        .map(|l| {
            let m = steps[l.step].0.values().next().expect("a model per step");
            let link = &m.links[l.link];
            let kind = if l.name.contains('/') { "object" } else { "robot" };
            Ok(RigLink {
                name: l.name.clone(),
                mesh: crate::model::object::merge(&link.name, &link.visuals).map_err(|e| failed("akr", &e))?,
                kind,
            })
        })
        .collect::<Result<Vec<_>, StageError>>()?;
    let (geometry, segments) = rig_geometry(&rig_links, &scene, objects);
    let first = steps[0].0.values().next().expect("a model per step");
    let base_link = base_link(first, &records[0]).map_err(|e| failed("akr", &e))?;
    let names: Vec<String> = links.iter().map(|l| l.name.clone()).collect();
    let rig = Rig { names: &names, base_link: &base_link, tcp_link: &records[0].tcp_link, geometry, segments };
    let poses = |k: usize| {
        crate::planning::sequence::episode_poses(&steps, &set.steps, &set.trajectories[k])
            .map(|(_, p)| p)
            .map_err(|e| failed("akr", &e))
    };
    let lengths: Vec<usize> = set.trajectories.iter().map(|t| t.positions.len()).collect();
    render_rig(gpu, st, seed, rig, &lengths, &poses, set.dt_s)
}

/// The link the virtual base's last joint moves (where `base` cameras mount).
fn base_link(
    model: &crate::model::kinematics::Model,
    record: &crate::model::akr::AkrRecord,
) -> Result<String, crate::model::kinematics::KinematicsError> {
    let j = model.joint(&record.joints[record.base.saturating_sub(1)])?;
    Ok(model.links[model.joints[j].child].name.clone())
}

/// What [`render_rig`] draws: the frames' names (cameras mount on them by name), the links that
/// `base` and `tcp` cameras use, and the geometry with its segments.
pub struct Rig<'a> {
    pub names: &'a [String],
    pub base_link: &'a str,
    pub tcp_link: &'a str,
    pub geometry: Geometry,
    pub segments: Vec<Segment>,
}

/// Renders trajectories of `rig` (`lengths[k]` samples each; `poses(k)`: per sample every
/// frame's world pose) every `st.stride`-th sample and the last, from every camera.
pub fn render_rig(
    gpu: &Gpu,
    st: &crate::pipeline::RenderSettings,
    seed: u64,
    rig: Rig<'_>,
    lengths: &[usize],
    poses: &dyn Fn(usize) -> Result<Vec<Vec<Isometry3<f64>>>, crate::engine::stage::StageError>,
    dt_s: f64,
) -> Result<(arrow_array::RecordBatch, RenderRecord), crate::engine::stage::StageError> {
    use crate::engine::stage::StageError;
    let failed = |what: &str, e: &dyn std::fmt::Display| StageError::Failed(format!("{what}: {e}"));
    let link = |l: &str| rig.names.iter().position(|n| n == l);
    let mut cameras = Vec::new();
    for c in &st.cameras {
        let w = c.width.unwrap_or(st.width);
        let h = c.height.unwrap_or(st.height);
        let mut intr = Intrinsics::from_fov(w, h, c.fov_y_rad);
        intr.fx = c.fx.unwrap_or(intr.fx);
        intr.fy = c.fy.unwrap_or(if c.fx.is_some() && c.fy.is_none() { intr.fx } else { intr.fy });
        intr.cx = c.cx.unwrap_or(intr.cx);
        intr.cy = c.cy.unwrap_or(intr.cy);
        let link = match c.link.as_str() {
            "world" => "world".to_string(),
            "base" => rig.base_link.to_string(),
            "tcp" => rig.tcp_link.to_string(),
            l => {
                link(l).ok_or_else(|| StageError::Param {
                    name: format!("cameras.{}.link", c.name),
                    message: format!("`{l}` is not a link of the AKR (nor world, base, tcp)"),
                })?;
                l.to_string()
            }
        };
        let mount = crate::model::kinematics::pose_from_xyz_rpy(c.xyz, c.rpy) * body_to_optical();
        cameras.push(CameraRecord {
            name: c.name.clone(),
            link,
            mount: crate::outputs::dataset::pose7(&mount),
            intrinsics: intr,
        });
    }
    // One renderer per camera.
    let mut renderers: Vec<Renderer> = Vec::new();
    if !lengths.is_empty() {
        for c in &cameras {
            renderers.push(Renderer::new(gpu, &rig.geometry, c.intrinsics).map_err(|e| failed("render", &e))?);
        }
    }
    let n = st.points as usize;
    let stride = st.stride.max(1) as usize;
    // Images are drawn one at a time (the device is one); their encoding and point clouds, the
    // larger share on a CPU, run in parallel over chunks of frames, in order.
    let mut rows = RenderRows { n, ..RenderRows::default() };
    let mut pending: Vec<(usize, usize, usize, Isometry3<f64>, Frame)> = Vec::new();
    let drain = |pending: &mut Vec<(usize, usize, usize, Isometry3<f64>, Frame)>, rows: &mut RenderRows| {
        use rayon::prelude::*;
        let done: Vec<Encoded> = pending
            .par_iter()
            .map(|(k, t, ci, cam, f)| {
                let c = &cameras[*ci];
                let cloud = back_project(f, &c.intrinsics, cam, st.crop_m.as_ref());
                let pick = farthest_points(
                    &cloud,
                    n,
                    n * CANDIDATES_PER_POINT,
                    Rng::derive(seed, ((*k as u64) << 32) ^ ((*t as u64) << 8) ^ *ci as u64).0,
                );
                Encoded {
                    rgb: rgb_png(f),
                    depth: depth_png(f),
                    seg: segment_png(f),
                    points: pick.iter().map(|&i| cloud[i]).collect(),
                }
            })
            .collect();
        for ((k, t, ci, cam, _), e) in pending.drain(..).zip(done) {
            rows.push(k, t, t as f64 * dt_s, &cameras[ci].name, &cam, e);
        }
    };
    let camera_links: Vec<Option<usize>> = cameras
        .iter()
        .map(|c| {
            if c.link == "world" {
                Ok(None)
            } else {
                link(&c.link).map(Some).ok_or_else(|| failed("akr", &format!("no link named `{}`", c.link)))
            }
        })
        .collect::<Result<_, _>>()?;
    for (k, &len) in lengths.iter().enumerate() {
        let Some(last) = len.checked_sub(1) else { continue };
        let all = poses(k)?;
        let steps: Vec<usize> = (0..len).step_by(stride).chain((last % stride != 0).then_some(last)).collect();
        for t in steps {
            let mut poses = all[t].clone();
            poses.push(Isometry3::identity());
            for (ci, _) in cameras.iter().enumerate() {
                let link_pose = camera_links[ci].map(|l| poses[l]).unwrap_or_else(Isometry3::identity);
                let cam = link_pose * crate::planning::problem::iso_of(&cameras[ci].mount);
                let f = renderers[ci].render(&poses, &cam).map_err(|e| failed("render", &e))?;
                pending.push((k, t, ci, cam, f));
            }
            if pending.len() >= FRAMES_PER_CHUNK {
                drain(&mut pending, &mut rows);
            }
        }
    }
    drain(&mut pending, &mut rows);
    let frames = rows.trajectory.len() as u64;
    let rec = RenderRecord {
        adapter: gpu.adapter.clone(),
        stride: st.stride,
        points: st.points,
        cameras,
        segments: rig.segments,
        frames,
    };
    Ok((rows.batch(), rec))
}

/// Frames drawn before their encoding runs (in parallel); bounds memory at about 1 MB each.
const FRAMES_PER_CHUNK: usize = 64;

/// One frame's PNGs and sampled points.
struct Encoded {
    rgb: Vec<u8>,
    depth: Vec<u8>,
    seg: Vec<u8>,
    points: Vec<Point>,
}

/// Columns of `render.parquet` as they fill.
#[derive(Default)]
struct RenderRows {
    /// Points per cloud.
    n: usize,
    trajectory: Vec<i32>,
    frame: Vec<i64>,
    ts: Vec<f64>,
    camera: Vec<String>,
    pose: Vec<f64>,
    rgb: Vec<Vec<u8>>,
    depth: Vec<Vec<u8>>,
    seg: Vec<Vec<u8>>,
    points: Vec<f32>,
    points_cam: Vec<f32>,
    points_rgb: Vec<u8>,
    points_seg: Vec<i32>,
    valid: Vec<i32>,
}

impl RenderRows {
    fn push(&mut self, k: usize, t: usize, ts: f64, camera: &str, cam: &Isometry3<f64>, e: Encoded) {
        let n = self.n;
        self.trajectory.push(k as i32);
        self.frame.push(t as i64);
        self.ts.push(ts);
        self.camera.push(camera.to_string());
        self.pose.extend_from_slice(&crate::outputs::dataset::pose7(cam));
        self.rgb.push(e.rgb);
        self.depth.push(e.depth);
        self.seg.push(e.seg);
        self.valid.push(e.points.len() as i32);
        for j in 0..n {
            match e.points.get(j).or_else(|| (!e.points.is_empty()).then(|| &e.points[j % e.points.len()])) {
                Some(p) => {
                    self.points.extend_from_slice(&p.world);
                    self.points_cam.extend_from_slice(&p.camera);
                    self.points_rgb.extend_from_slice(&p.rgb);
                    self.points_seg.push(p.segment as i32);
                }
                None => {
                    self.points.extend_from_slice(&[0.0; 3]);
                    self.points_cam.extend_from_slice(&[0.0; 3]);
                    self.points_rgb.extend_from_slice(&[0; 3]);
                    self.points_seg.push(0);
                }
            }
        }
    }

    fn batch(self) -> arrow_array::RecordBatch {
        let n = self.n;
        use arrow_array::{
            Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int32Array, StringArray, UInt8Array,
        };
        use arrow_schema::{DataType, Field};
        use std::sync::Arc;
        let nested = |inner: ArrayRef, dt: DataType| -> ArrayRef {
            let item = Arc::new(Field::new("item", dt, false));
            let triples = FixedSizeListArray::new(item, 3, inner, None);
            let outer = Arc::new(Field::new("item", triples.data_type().clone(), false));
            Arc::new(FixedSizeListArray::new(outer, n as i32, Arc::new(triples), None))
        };
        let bin = |v: Vec<Vec<u8>>| Arc::new(BinaryArray::from_iter_values(v)) as ArrayRef;
        let seg_item = Arc::new(Field::new("item", DataType::Int32, false));
        crate::outputs::dataset::batch(vec![
            ("trajectory", Arc::new(Int32Array::from(self.trajectory))),
            ("frame_index", Arc::new(arrow_array::Int64Array::from(self.frame))),
            ("camera", Arc::new(StringArray::from(self.camera))),
            ("timestamp_s", Arc::new(arrow_array::Float64Array::from(self.ts))),
            ("camera_pose", crate::outputs::dataset::fixed_f64(self.pose, 7)),
            ("rgb_png", bin(self.rgb)),
            ("depth_png", bin(self.depth)),
            ("segmentation_png", bin(self.seg)),
            ("points", nested(Arc::new(Float32Array::from(self.points)), DataType::Float32)),
            ("points_camera", nested(Arc::new(Float32Array::from(self.points_cam)), DataType::Float32)),
            ("points_rgb", nested(Arc::new(UInt8Array::from(self.points_rgb)), DataType::UInt8)),
            (
                "points_segment",
                Arc::new(FixedSizeListArray::new(
                    seg_item,
                    n as i32,
                    Arc::new(Int32Array::from(self.points_seg)),
                    None,
                )),
            ),
            ("points_valid", Arc::new(Int32Array::from(self.valid))),
        ])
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

    #[test]
    fn farthest_points_spread_and_repeat() {
        let pts: Vec<Point> = (0..1000)
            .map(|i| Point {
                world: [(i % 10) as f32, (i / 10 % 10) as f32, (i / 100) as f32],
                camera: [0.0; 3],
                rgb: [0; 3],
                segment: 0,
            })
            .collect();
        let a = farthest_points(&pts, 8, 500, 3);
        assert_eq!(a, farthest_points(&pts, 8, 500, 3));
        assert_eq!(a.len(), 8);
        // Eight samples of a 10x10x10 lattice by FPS reach its corners region: spread > 6 m.
        let spread = a.iter().flat_map(|&i| a.iter().map(move |&j| (i, j))).map(|(i, j)| {
            let (p, q) = (pts[i].world, pts[j].world);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        });
        assert!(spread.fold(0f32, f32::max) > 6.0);
    }
}
