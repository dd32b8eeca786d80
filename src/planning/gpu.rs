//! The planner's GPU backend: the per-configuration evaluation of [`crate::planning::problem`] (FK, sphere
//! placement, tip residual, ESDF and floor clearances, sphere pairs, cost, gradient and
//! Gauss-Newton matrix) as one WGSL compute kernel (`shaders/akr_eval.wgsl`) run through wgpu.
//!
//! Any adapter wgpu finds runs it: a real GPU, or on machines without one Mesa's software
//! adapters (llvmpipe through GL, lavapipe through Vulkan). [`Gpu::new`] takes whether a
//! software adapter is acceptable (tests: yes; `--backend auto`: no, it means a real GPU or the
//! CPU).
//!
//! Three entry points share the tables: `main`, one invocation per configuration (FK, tip,
//! world terms; it stores the link poses for the next one), `pairs_main`, [`PAIR_CHUNKS`]
//! invocations per (configuration, link pair), each taking every `PAIR_CHUNKS`-th sphere of the
//! pair's first link, and `reduce_main`, which adds a configuration's pair records into its
//! record. Mesa's software adapters end an invocation's loops silently once 65,535 iterations
//! have run in it (all loops together), so the kernel keeps its loops independent of the
//! contacts' number (contacts are summed in straight-line code, see the shader's header) and
//! [`Evaluator::new`] refuses, on a software adapter, a problem whose tables could go past it.
//!
//! [`Evaluator`] implements [`crate::planning::trajopt::Evaluate`]: the trajectory optimiser's batches
//! (every waypoint and midpoint of every pair in a round) run here under `--backend gpu`.
//! A problem with frozen links (an object left standing, `Problem::freeze`) is an ordinary model
//! here too. [`Run`] is a stage's device for `crate::planning::trajopt::TrajConfig::device`: the
//! single optimisations of grasp switching, rescues, pick and place and a sequence's join run on
//! it one at a time, the kernel's pipelines compiled once per [`Gpu`].
//!
//! Invariants: the problem's tables (joints, links, spheres, pairs, the field) are uploaded once
//! per [`Evaluator`] and stay on the device, as do the batch buffers (grown when a batch needs
//! more); each evaluation uploads only the configurations and reads back one record per
//! configuration (cost, `g`, `H`), in batches whose pair records fit `PAIR_BUDGET_BYTES`. The kernel computes in f32; the CPU
//! backend in f64, so the two agree to float tolerance, not bit for bit. [`SHADER`]'s text is
//! what a backend fingerprint hashes.

use crate::model::kinematics::{JointKind, Source};
use crate::planning::pair::{PairJob, seeded};
use crate::planning::postprocess::{Finished, Reason, finish};
use crate::planning::problem::{Constraint, Problem, Scales};
use crate::planning::trajectory::{Planned, Trajectory};
use crate::planning::trajopt::{EvalError, Evaluate, TermSink, TrajConfig, optimise_batch, scales};
use std::sync::{Arc, Mutex};
use wgpu::util::DeviceExt;

/// The kernel's source.
pub(crate) const SHADER: &str = include_str!("../../shaders/akr_eval.wgsl");
/// Limits compiled into the kernel.
pub(crate) const MAX_LINKS: usize = 64;
pub(crate) const MAX_DOF: usize = 16;
/// Storage buffers the kernel binds.
const STORAGE_BUFFERS: u32 = 12;
/// Invocations per (configuration, link pair), as in the kernel.
pub(crate) const PAIR_CHUNKS: usize = 4;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    #[error("no GPU adapter{}", if *.software_allowed { INSTALL_HINT } else { " (software adapters were not allowed)" })]
    NoAdapter { software_allowed: bool },
    #[error("requesting a device from {adapter}: {message}")]
    Device { adapter: String, message: String },
    #[error("the problem does not fit the kernel: {0}")]
    TooLarge(String),
    #[error("reading results back: {0}")]
    Readback(String),
    /// wgpu refused an operation (validation, out of memory, an internal error).
    #[error("{during} on {adapter}: {message}")]
    Wgpu { adapter: String, during: String, message: String },
}

/// What to install where wgpu finds no adapter at all.
pub const INSTALL_HINT: &str = ": wgpu found no Vulkan, OpenGL/GLES, Metal or DX12 adapter; on Linux install Mesa's \
drivers (Debian/Ubuntu: `apt install mesa-vulkan-drivers libegl1`; Fedora: `dnf install mesa-vulkan-drivers \
mesa-libEGL`), or pick one with WGPU_BACKEND=vulkan|gl";

/// What identifies the planner's device results in a key: the adapter and the kernel's source
/// (f32 results may differ between devices, never between runs on one).
pub(crate) fn fingerprint(gpu: &Gpu) -> String {
    format!("wgpu {} akr_eval {}", gpu.adapter, &blake3::hash(SHADER.as_bytes()).to_hex()[..16])
}

/// A device to run kernels on (cloning shares it).
#[derive(Clone)]
pub struct Gpu {
    handle: wgpu::Adapter,
    device: wgpu::Device,
    queue: wgpu::Queue,
    /// Errors wgpu raised outside any error scope (its default handler would panic).
    uncaptured: Arc<Mutex<Vec<String>>>,
    /// The adapter's name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Gl, Cpu)`.
    pub adapter: String,
    pub software: bool,
    /// The planner's compiled kernel, built by the first [`Evaluator`] and shared by all.
    kernels: Arc<std::sync::OnceLock<Kernels>>,
}

/// The planner kernel's pipelines and their bind group layout (they depend on [`SHADER`]
/// alone, not on a problem).
#[derive(Clone)]
struct Kernels {
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
    pairs_pipeline: wgpu::ComputePipeline,
    reduce_pipeline: wgpu::ComputePipeline,
}

impl Gpu {
    /// The first adapter wgpu offers (from the environment's `WGPU_BACKEND` if set), refusing
    /// software ones unless `allow_software`.
    pub fn new(allow_software: bool) -> Result<Gpu, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|_| GpuError::NoAdapter { software_allowed: allow_software })?;
        let info = adapter.get_info();
        let software = info.device_type == wgpu::DeviceType::Cpu;
        if software && !allow_software {
            return Err(GpuError::NoAdapter { software_allowed: false });
        }
        let name = format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type);
        let mut limits = wgpu::Limits::downlevel_defaults();
        let al = adapter.limits();
        limits.max_storage_buffer_binding_size = al.max_storage_buffer_binding_size;
        limits.max_buffer_size = al.max_buffer_size;
        if al.max_storage_buffers_per_shader_stage < STORAGE_BUFFERS {
            return Err(GpuError::Device {
                adapter: name,
                message: format!(
                    "{} storage buffers per shader stage, the kernel binds {STORAGE_BUFFERS}",
                    al.max_storage_buffers_per_shader_stage
                ),
            });
        }
        limits.max_storage_buffers_per_shader_stage = STORAGE_BUFFERS;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("automoma"),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device { adapter: name.clone(), message: e.to_string() })?;
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&uncaptured);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().unwrap_or_else(|p| p.into_inner()).push(e.to_string());
        }));
        let kernels = Arc::new(std::sync::OnceLock::new());
        Ok(Gpu { handle: adapter, device, queue, uncaptured, adapter: name, software, kernels })
    }

    /// The planner's kernel, compiled on first use (under its own error scope, so a failed
    /// compilation is an error and is not kept).
    fn kernels(&self) -> Result<Kernels, GpuError> {
        if let Some(k) = self.kernels.get() {
            return Ok(k.clone());
        }
        let k = self.checked("compiling the planner's kernel", || self.compile())?;
        Ok(self.kernels.get_or_init(|| k).clone())
    }

    fn compile(&self) -> Kernels {
        let d = &self.device;
        let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("akr_eval"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let entry = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None },
            count: None,
        };
        let mut entries = vec![entry(0, wgpu::BufferBindingType::Uniform)];
        for b in 1..=9 {
            entries.push(entry(b, wgpu::BufferBindingType::Storage { read_only: true }));
        }
        entries.push(entry(10, wgpu::BufferBindingType::Storage { read_only: false }));
        entries.push(entry(11, wgpu::BufferBindingType::Storage { read_only: false }));
        entries.push(entry(12, wgpu::BufferBindingType::Storage { read_only: false }));
        let layout =
            d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("akr_eval"), entries: &entries });
        let pl = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("akr_eval"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let compute = |label: &str, entry: &str| {
            d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        Kernels {
            pipeline: compute("akr_eval", "main"),
            pairs_pipeline: compute("akr_eval_pairs", "pairs_main"),
            reduce_pipeline: compute("akr_eval_reduce", "reduce_main"),
            layout,
        }
    }

    /// Whether the adapter can draw into `format` (GL and GLES cannot draw into `R32Float`).
    pub(crate) fn renderable(&self, format: wgpu::TextureFormat) -> bool {
        let f = self.handle.get_texture_format_features(format);
        f.allowed_usages.contains(wgpu::TextureUsages::RENDER_ATTACHMENT)
    }

    /// Runs `work` (wgpu calls on this thread) under error scopes, so that what wgpu refuses
    /// becomes [`GpuError::Wgpu`] naming `during`, never wgpu's panicking default handler.
    pub(crate) fn checked<R>(&self, during: &str, work: impl FnOnce() -> R) -> Result<R, GpuError> {
        let scopes = [wgpu::ErrorFilter::Validation, wgpu::ErrorFilter::OutOfMemory, wgpu::ErrorFilter::Internal]
            .map(|f| self.device.push_error_scope(f));
        let out = work();
        let mut errors: Vec<String> =
            scopes.into_iter().rev().filter_map(|g| pollster::block_on(g.pop())).map(|e| e.to_string()).collect();
        errors.append(&mut self.uncaptured.lock().unwrap_or_else(|p| p.into_inner()));
        match errors.is_empty() {
            true => Ok(out),
            false => Err(GpuError::Wgpu {
                adapter: self.adapter.clone(),
                during: during.into(),
                message: errors.join("; ").trim().to_string(),
            }),
        }
    }

    pub(crate) fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub(crate) fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n_configs: u32,
    dof: u32,
    n_joints: u32,
    n_links: u32,
    n_pairs: u32,
    target: u32,
    constraint: u32,
    root: u32,
    dims: [u32; 4],
    grid: [f32; 4],
    target_t: [f32; 4],
    target_r: [[f32; 4]; 3],
    scales: [f32; 4],
    scales2: [f32; 4],
}

/// One configuration's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Eval {
    pub cost: f64,
    pub g: Vec<f64>,
    /// Row major, `dof x dof`.
    pub h: Vec<f64>,
}

/// A problem resident on the device.
pub struct Evaluator<'g> {
    gpu: &'g Gpu,
    pipeline: wgpu::ComputePipeline,
    pairs_pipeline: wgpu::ComputePipeline,
    reduce_pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    statics: Vec<wgpu::Buffer>,
    params: Params,
    dof: usize,
    /// Most configurations per dispatch (the pair records' buffer stays within its budget).
    batch: usize,
    /// The per-batch buffers, kept between calls and grown when a call needs more.
    buffers: std::sync::Mutex<Option<Buffers>>,
}

/// Buffers of one batch: configurations in, records out.
struct Buffers {
    capacity: usize,
    uniform: wgpu::Buffer,
    q: wgpu::Buffer,
    out: wgpu::Buffer,
    readback: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// Loop iterations Mesa's software adapters run in one invocation, all loops together, before
/// they end its loops silently (gallivm's loop limiter, `LP_MAX_TGSI_LOOP_ITERATIONS`).
const SOFTWARE_LOOP_LIMIT: usize = 65_535;

/// What bounds the kernel's loops: DoF, joints, spheres and movable ancestors per link, pairs.
struct Shape {
    dof: usize,
    joints: usize,
    spheres: Vec<usize>,
    above: Vec<usize>,
    pairs: Vec<(usize, usize)>,
}

impl Shape {
    /// Refuses a shape whose loops could pass the software adapters' limit.
    fn fits_software(&self, adapter: &str) -> Result<(), GpuError> {
        let n = self.loop_iterations();
        if n <= SOFTWARE_LOOP_LIMIT {
            return Ok(());
        }
        Err(GpuError::TooLarge(format!(
            "an invocation may run {n} loop iterations; {adapter} ends an invocation's loops after {SOFTWARE_LOOP_LIMIT}"
        )))
    }

    /// The most loop iterations one invocation of any entry point may run, whatever the
    /// configuration (every sphere in contact), counting as the software adapters do: lanes
    /// of one SIMD vector share the count, so per-pair factors are taken at their maxima.
    fn loop_iterations(&self) -> usize {
        let (n, links) = (self.dof, self.spheres.len());
        let stride = 1 + n + n * n;
        let flush = |k: usize| k + k * k;
        let max_above = self.above.iter().copied().max().unwrap_or(0);
        // `main`: FK, storing poses, clearing the record, six tip rows, then per link the
        // bound's and every sphere's field sample (3 each) and one flush.
        let tip = 6 * (MAX_DOF + max_above + n * (1 + n));
        let world: usize = (0..links).map(|l| 4 + 4 * self.spheres[l] + flush(self.above[l])).sum();
        let main = self.joints + (links + self.joints) + stride + tip + world;
        // `pairs_main`: a chunk of the first link's spheres against the second's, clearing and
        // loading, one flush over both links' ancestors.
        let max_a = self.pairs.iter().map(|p| self.spheres[p.0]).max().unwrap_or(0);
        let max_b = self.pairs.iter().map(|p| self.spheres[p.1]).max().unwrap_or(0);
        let pairs = max_a.div_ceil(PAIR_CHUNKS) * (1 + max_b) + stride + 2 * max_above + flush(2 * max_above);
        let reduce = self.pairs.len().max(1) * PAIR_CHUNKS;
        main.max(pairs).max(reduce)
    }
}

/// Bytes the pair records of one batch may take on the device.
const PAIR_BUDGET_BYTES: u64 = 128 << 20;
/// Most workgroups of one dispatch (WebGPU's guaranteed limit per dimension).
const MAX_WORKGROUPS: usize = 65_535;

fn storage(device: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    // Empty bindings are not allowed: pad to one word.
    let data: &[u8] = if bytes.is_empty() { &[0; 4] } else { bytes };
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: data,
        usage: wgpu::BufferUsages::STORAGE,
    })
}

impl<'g> Evaluator<'g> {
    /// Uploads `p`'s tables for evaluation with residual scales `s`.
    pub fn new(gpu: &'g Gpu, p: &Problem, s: &Scales) -> Result<Evaluator<'g>, GpuError> {
        gpu.checked("uploading the planner's kernel and tables", || Self::upload(gpu, p, s))?
    }

    fn upload(gpu: &'g Gpu, p: &Problem, s: &Scales) -> Result<Evaluator<'g>, GpuError> {
        let m = &p.model;
        if m.links.len() > MAX_LINKS || p.n > MAX_DOF {
            return Err(GpuError::TooLarge(format!(
                "{} links (at most {MAX_LINKS}), {} DoF (at most {MAX_DOF})",
                m.links.len(),
                p.n
            )));
        }
        let mut jf: Vec<f32> = Vec::with_capacity(m.joints.len() * 20);
        let mut ju: Vec<u32> = Vec::with_capacity(m.joints.len() * 4);
        for j in &m.joints {
            let r = j.origin.rotation.to_rotation_matrix();
            let r = r.matrix();
            let t = j.origin.translation.vector;
            let (col, mult, off) = match j.source {
                Source::None => (u32::MAX, 1.0, 0.0),
                Source::Active(i) => (i as u32, 1.0, 0.0),
                Source::Mimic { leader, multiplier, offset } => (leader as u32, multiplier, offset),
            };
            for a in 0..3 {
                for b in 0..3 {
                    jf.push(r[(a, b)] as f32);
                }
            }
            jf.extend([t.x, t.y, t.z, j.axis.x, j.axis.y, j.axis.z, mult, off, 0.0, 0.0, 0.0].map(|v| v as f32));
            let kind = match j.kind {
                JointKind::Fixed => 0,
                JointKind::Revolute | JointKind::Continuous => 1,
                JointKind::Prismatic => 2,
            };
            ju.extend([j.parent as u32, j.child as u32, if col == u32::MAX { 0 } else { kind }, col]);
        }
        let crate::geometry::collision::BodyTables { links, spheres, pairs } = p.body.tables();
        if gpu.software {
            let spheres = links.iter().map(|l| l.1).collect();
            let above = (0..links.len()).map(|l| p.movable_joints_above(l).len()).collect();
            Shape { dof: p.n, joints: m.joints.len(), spheres, above, pairs: pairs.clone() }
                .fits_software(&gpu.adapter)?;
        }
        let mut lf: Vec<f32> = Vec::new();
        let mut lu: Vec<u32> = Vec::new();
        let mut above: Vec<u32> = Vec::new();
        for (l, (first, count, flag, c, r, slack)) in links.iter().enumerate() {
            lf.extend([c.x, c.y, c.z, *r, *slack, 0.0, 0.0, 0.0].map(|v| v as f32));
            let list = p.movable_joints_above(l);
            lu.extend([*first as u32, *count as u32, *flag, above.len() as u32]);
            above.push(list.len() as u32);
            above.extend(list.iter().map(|&j| j as u32));
        }
        let sph: Vec<f32> = spheres.iter().flat_map(|s| s.map(|v| v as f32)).collect();
        let pr: Vec<u32> = pairs.iter().flat_map(|&(a, b)| [a as u32, b as u32]).collect();
        let field = &p.world.field;
        let g = &field.grid;
        let (tl, tref) = &p.target;
        let rr = tref.rotation.to_rotation_matrix();
        let rr = rr.matrix();
        let params = Params {
            n_configs: 0,
            dof: p.n as u32,
            n_joints: m.joints.len() as u32,
            n_links: m.links.len() as u32,
            n_pairs: pairs.len() as u32,
            target: *tl as u32,
            constraint: match p.constraint {
                Constraint::Fixed => 0,
                Constraint::Planar => 1,
                Constraint::Free => 2,
            },
            root: m.root as u32,
            dims: [g.dims[0] as u32, g.dims[1] as u32, g.dims[2] as u32, 0],
            grid: [g.origin.x as f32, g.origin.y as f32, g.origin.z as f32, g.voxel as f32],
            target_t: [tref.translation.x as f32, tref.translation.y as f32, tref.translation.z as f32, 0.0],
            target_r: [0, 1, 2].map(|a| [rr[(a, 0)] as f32, rr[(a, 1)] as f32, rr[(a, 2)] as f32, 0.0]),
            scales: [s.tip_position as f32, s.tip_rotation as f32, s.collision as f32, s.activation as f32],
            scales2: [s.pair_activation as f32, 0.0, 0.0, 0.0],
        };
        let d = &gpu.device;
        let statics = vec![
            storage(d, "joint_f", bytemuck::cast_slice(&jf)),
            storage(d, "joint_u", bytemuck::cast_slice(&ju)),
            storage(d, "link_f", bytemuck::cast_slice(&lf)),
            storage(d, "link_u", bytemuck::cast_slice(&lu)),
            storage(d, "above", bytemuck::cast_slice(&above)),
            storage(d, "spheres", bytemuck::cast_slice(&sph)),
            storage(d, "pairs", bytemuck::cast_slice(&pr)),
            storage(d, "field", bytemuck::cast_slice(&field.dist)),
        ];
        let Kernels { layout, pipeline, pairs_pipeline, reduce_pipeline } = gpu.kernels()?;
        let stride = 1 + p.n + p.n * p.n;
        let np = pairs.len().max(1) * PAIR_CHUNKS;
        let budget = PAIR_BUDGET_BYTES.min(d.limits().max_storage_buffer_binding_size);
        let batch = ((budget / (np * stride * 4) as u64) as usize)
            .min(MAX_WORKGROUPS * 64 / np)
            .min(MAX_WORKGROUPS * 64 / stride)
            .max(1);
        Ok(Evaluator {
            gpu,
            pipeline,
            pairs_pipeline,
            reduce_pipeline,
            layout,
            statics,
            params,
            dof: p.n,
            batch,
            buffers: std::sync::Mutex::new(None),
        })
    }

    fn buffers(&self, need: usize) -> Buffers {
        let d = &self.gpu.device;
        let capacity = need.next_power_of_two().min(self.batch);
        let stride = 1 + self.dof + self.dof * self.dof;
        let np = (self.params.n_pairs as usize).max(1) * PAIR_CHUNKS;
        let buffer = |label: &str, size: usize, usage: wgpu::BufferUsages| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size as u64,
                usage,
                mapped_at_creation: false,
            })
        };
        let uniform =
            buffer("params", std::mem::size_of::<Params>(), wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST);
        let q = buffer("q", capacity * self.dof * 4, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST);
        let out = buffer("out", capacity * stride * 4, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC);
        let pair = buffer("pair_out", capacity * np * stride * 4, wgpu::BufferUsages::STORAGE);
        let readback =
            buffer("readback", capacity * stride * 4, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST);
        let poses = buffer(
            "poses",
            capacity * (12 * self.params.n_links as usize + 6 * self.params.n_joints as usize) * 4,
            wgpu::BufferUsages::STORAGE,
        );
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
        for (i, b) in self.statics.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() });
        }
        entries.push(wgpu::BindGroupEntry { binding: 9, resource: q.as_entire_binding() });
        entries.push(wgpu::BindGroupEntry { binding: 10, resource: out.as_entire_binding() });
        entries.push(wgpu::BindGroupEntry { binding: 11, resource: pair.as_entire_binding() });
        entries.push(wgpu::BindGroupEntry { binding: 12, resource: poses.as_entire_binding() });
        let bind = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("akr_eval"),
            layout: &self.layout,
            entries: &entries,
        });
        Buffers { capacity, uniform, q, out, readback, bind }
    }

    /// Evaluates every configuration of `configs` (each `dof` values): per batch one upload of
    /// the configurations, three dispatches (terms, pair terms, their sum) and one readback of a
    /// record per configuration.
    pub fn eval(&self, configs: &[Vec<f64>]) -> Result<Vec<Eval>, GpuError> {
        let mut out = Vec::with_capacity(configs.len());
        for chunk in configs.chunks(self.batch) {
            self.gpu.checked("evaluating a batch", || self.eval_batch(chunk, &mut out))??;
        }
        Ok(out)
    }

    fn eval_batch(&self, configs: &[Vec<f64>], into: &mut Vec<Eval>) -> Result<(), GpuError> {
        let (d, queue) = (&self.gpu.device, &self.gpu.queue);
        let n = configs.len();
        let dof = self.dof;
        let mut guard = self.buffers.lock().unwrap_or_else(|e| e.into_inner());
        if guard.as_ref().is_none_or(|b| b.capacity < n) {
            *guard = Some(self.buffers(n));
        }
        let b = guard.as_ref().expect("allocated above");
        let mut params = self.params;
        params.n_configs = n as u32;
        queue.write_buffer(&b.uniform, 0, bytemuck::bytes_of(&params));
        let q: Vec<f32> = configs.iter().flat_map(|c| c.iter().map(|v| *v as f32)).collect();
        queue.write_buffer(&b.q, 0, bytemuck::cast_slice(&q));
        let stride = 1 + dof + dof * dof;
        let size = (n * stride * 4) as u64;
        let np = (self.params.n_pairs as usize).max(1) * PAIR_CHUNKS;
        let mut enc = d.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("akr_eval") });
        {
            let mut pass = enc
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("akr_eval"), timestamp_writes: None });
            pass.set_bind_group(0, &b.bind, &[]);
            pass.set_pipeline(&self.pipeline);
            pass.dispatch_workgroups((n as u32).div_ceil(64), 1, 1);
            if self.params.n_pairs > 0 {
                pass.set_pipeline(&self.pairs_pipeline);
                pass.dispatch_workgroups(((n * np) as u32).div_ceil(64), 1, 1);
                pass.set_pipeline(&self.reduce_pipeline);
                pass.dispatch_workgroups(((n * stride) as u32).div_ceil(64), 1, 1);
            }
        }
        enc.copy_buffer_to_buffer(&b.out, 0, &b.readback, 0, size);
        queue.submit([enc.finish()]);
        let slice = b.readback.slice(..size);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        d.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::Readback(e.to_string()))?;
        rx.recv().map_err(|e| GpuError::Readback(e.to_string()))?.map_err(|e| GpuError::Readback(e.to_string()))?;
        let data = slice.get_mapped_range().map_err(|e| GpuError::Readback(e.to_string()))?;
        let f: &[f32] = bytemuck::cast_slice(&data);
        for c in 0..n {
            let r = &f[c * stride..(c + 1) * stride];
            into.push(Eval {
                cost: r[0] as f64,
                g: r[1..1 + dof].iter().map(|v| *v as f64).collect(),
                h: r[1 + dof..].iter().map(|v| *v as f64).collect(),
            });
        }
        drop(data);
        b.readback.unmap();
        Ok(())
    }
}

impl From<GpuError> for EvalError {
    fn from(e: GpuError) -> EvalError {
        EvalError(e.to_string())
    }
}

impl Evaluate for Evaluator<'_> {
    fn costs(&self, configs: &[Vec<f64>]) -> Result<Vec<f64>, EvalError> {
        Ok(self.eval(configs)?.into_iter().map(|e| e.cost).collect())
    }
    fn terms(&self, configs: &[Vec<f64>], f: &mut TermSink<'_>) -> Result<(), EvalError> {
        for (i, e) in self.eval(configs)?.iter().enumerate() {
            f(i, e.cost, &e.g, &e.h);
        }
        Ok(())
    }
}

/// A stage's run on a device: every optimisation of a [`TrajConfig`] whose `device` it is runs
/// on `gpu` (the batched pairs through [`plan_pairs_on`], and the single segments and transitions
/// of grasp switching, rescues, pick and place and a sequence's join through
/// `crate::planning::trajopt::optimise`), and the first failure is kept for the stage to
/// fail on ([`Run::failure`]).
#[derive(Debug)]
pub struct Run {
    gpu: Arc<Gpu>,
    failure: Mutex<Option<String>>,
}

impl Run {
    pub fn new(gpu: Arc<Gpu>) -> Run {
        Run { gpu, failure: Mutex::new(None) }
    }

    /// The first evaluation that failed on the device, if any did.
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("adapter", &self.adapter).finish_non_exhaustive()
    }
}

impl crate::planning::trajopt::Device for Run {
    fn evaluator<'a>(&'a self, p: &Problem, s: &Scales) -> Result<Box<dyn Evaluate + 'a>, EvalError> {
        Ok(Box::new(Evaluator::new(&self.gpu, p, s)?))
    }
    fn failed(&self, e: EvalError) {
        self.failure.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e.0);
    }
}

/// [`crate::planning::pair::plan_pair`] for many pairs at once on a device: per problem (grasp) and seed round, every
/// pair still without a valid trajectory is optimised in one [`optimise_batch`] on a
/// [`Evaluator`] (the problem's tables uploaded once), then timed and checked on
/// the CPU (rayon) in f64. Results come in the order of `jobs`.
pub fn plan_pairs_on(
    gpu: &Gpu,
    jobs: &[PairJob<'_>],
    cfg: &TrajConfig,
    seeds: usize,
) -> Result<Vec<Planned>, EvalError> {
    use rayon::prelude::*;
    let mut spent = vec![0usize; jobs.len()];
    let mut out: Vec<Result<Trajectory, Reason>> = vec![Err("no_seed"); jobs.len()];
    let s = scales(cfg);
    let mut grasps: Vec<usize> = jobs.iter().map(|j| j.p.grasp).collect();
    grasps.sort_unstable();
    grasps.dedup();
    for g in grasps {
        let mut open: Vec<usize> = (0..jobs.len()).filter(|&i| jobs[i].p.grasp == g).collect();
        let p = jobs[open[0]].p;
        let ev = Evaluator::new(gpu, p, &s)?;
        for k in 0..seeds.max(1) {
            if open.is_empty() {
                break;
            }
            let mut ws: Vec<Vec<Vec<f64>>> =
                open.iter().map(|&i| seeded(p, jobs[i].start, jobs[i].goal, cfg, jobs[i].seed, k)).collect();
            let used = optimise_batch(&ev, p, &mut ws, cfg)?;
            let done: Vec<Finished> = ws.par_iter().map(|w| finish(p, w, cfg)).collect();
            let mut still = Vec::new();
            for ((&i, it), r) in open.iter().zip(used).zip(done) {
                spent[i] += it;
                match r {
                    Ok((x, mut m)) => {
                        m.iterations = spent[i];
                        m.seed = k;
                        out[i] = Ok(Trajectory {
                            grasp: p.grasp,
                            pair: [0, 0],
                            positions: x,
                            metrics: m,
                            segments: Vec::new(),
                            parts: Vec::new(),
                            exact: None,
                        });
                    }
                    Err(r) => {
                        out[i] = Err(r);
                        still.push(i);
                    }
                }
            }
            open = still;
        }
    }
    Ok(out.into_iter().zip(spent).collect())
}

#[cfg(test)]
#[path = "gpu_tests.rs"]
mod tests;
