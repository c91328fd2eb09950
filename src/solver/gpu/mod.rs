//! The GPU path: WGSL compute kernels (`shaders/*.wgsl`) driven through wgpu, giving the answers
//! of the CPU reference path (`solver::cpu`). One host module per kernel file (`grid` drives
//! `shaders/grid.wgsl`, ...); `engine` holds the buffers and encodes the steps; [`GpuSolver`]
//! (one system, implements [`Solver`]) and [`GpuEnsemble`] (many independent systems advancing in
//! the same dispatches) sit on top. Design, precision strategy and limits: docs/GPU.md.

pub mod bonds;
pub mod contacts;
pub mod decide;
pub mod engine;
pub mod grid;
pub mod integrate;
pub mod laws;
pub mod layout;
pub mod scan;
pub mod walls;
pub mod watch;

mod solver;
pub use solver::{GpuEnsemble, GpuOptions, GpuSolver};

use super::SolverError;
use std::sync::Arc;

/// Shared declarations prepended to every kernel.
pub const COMMON_WGSL: &str = include_str!("../../../shaders/common.wgsl");
/// The laws, prepended to every kernel after the common declarations.
pub const LAWS_WGSL: &str = include_str!("../../../shaders/laws.wgsl");

/// The full source of a kernel file: common declarations, the laws, then the kernel.
pub fn kernel_source(body: &str) -> String {
    format!("{COMMON_WGSL}\n{LAWS_WGSL}\n{body}")
}

/// Every kernel file with its entry points and binding count, for tests and tools.
pub fn all_kernels() -> Vec<(&'static str, &'static str, &'static [&'static str], u32)> {
    vec![
        ("decide", decide::SOURCE, decide::ENTRIES, decide::BINDINGS),
        ("grid", grid::SOURCE, grid::ENTRIES, grid::BINDINGS),
        ("scan", scan::SOURCE, scan::ENTRIES, scan::BINDINGS),
        ("contacts", contacts::SOURCE, contacts::ENTRIES, contacts::BINDINGS),
        ("bonds", bonds::SOURCE, bonds::ENTRIES, bonds::BINDINGS),
        ("integrate", integrate::SOURCE, integrate::ENTRIES, integrate::BINDINGS),
        ("walls", walls::SOURCE, walls::ENTRIES, walls::BINDINGS),
        ("watch", watch::SOURCE, watch::ENTRIES, watch::BINDINGS),
        ("laws", laws::SOURCE, laws::ENTRIES, laws::BINDINGS),
    ]
}

fn gpu_err(e: impl std::fmt::Display) -> SolverError {
    SolverError::Gpu(e.to_string())
}

/// An open adapter, device and queue.
pub struct GpuContext {
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
}

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle())
}

fn is_hardware(t: wgpu::DeviceType) -> bool {
    matches!(t, wgpu::DeviceType::DiscreteGpu | wgpu::DeviceType::IntegratedGpu)
}

/// True when a hardware adapter (discrete or integrated GPU) is present (for `--backend auto`).
pub fn hardware_gpu_available() -> bool {
    let inst = instance();
    pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()))
        .iter()
        .any(|a| is_hardware(a.get_info().device_type))
}

/// Opens the best adapter (a hardware GPU first, else a software one such as lavapipe) with the
/// adapter's own limits. With `require_hardware`, a software adapter is an error.
pub fn open_device(require_hardware: bool) -> Result<GpuContext, SolverError> {
    let inst = instance();
    let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
    let rank = |t: wgpu::DeviceType| match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    let adapter = adapters
        .into_iter()
        .filter(|a| a.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS))
        .min_by_key(|a| rank(a.get_info().device_type))
        .ok_or_else(|| {
            SolverError::Gpu("no wgpu adapter with compute shaders found (install a Vulkan driver, e.g. mesa-vulkan-drivers for lavapipe)".into())
        })?;
    let info = adapter.get_info();
    if require_hardware && !is_hardware(info.device_type) {
        return Err(SolverError::Gpu(format!(
            "a hardware GPU was required, but the best adapter is {} ({:?}, {:?})",
            info.name, info.backend, info.device_type
        )));
    }
    let limits = adapter.limits();
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("gpu-dem"),
        required_features: wgpu::Features::empty(),
        required_limits: limits.clone(),
        experimental_features: wgpu::ExperimentalFeatures::default(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    }))
    .map_err(gpu_err)?;
    Ok(GpuContext {
        adapter,
        device,
        queue,
        info,
        limits,
    })
}

/// Opens a device or, outside CI, returns None so a test can print SKIP. In CI (`CI=true`) a
/// missing adapter panics: GPU tests never pass by skipping there.
pub fn open_device_for_tests() -> Option<Arc<GpuContext>> {
    match open_device(false) {
        Ok(c) => Some(Arc::new(c)),
        Err(e) => {
            if std::env::var("CI").as_deref() == Ok("true") {
                panic!("CI=true and no GPU adapter: {e}");
            }
            eprintln!("SKIP: no GPU adapter ({e})");
            None
        }
    }
}

impl GpuContext {
    /// "gpu (llvmpipe (LLVM ...), Vulkan, Cpu)"
    pub fn describe(&self) -> String {
        format!("gpu ({}, {:?}, {:?})", self.info.name, self.info.backend, self.info.device_type)
    }

    /// Creates a storage buffer (also copy source and destination) with contents.
    pub fn storage<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        self.storage_usage(label, data, wgpu::BufferUsages::empty())
    }

    /// As [`Self::storage`], with extra usages. Empty data gets one zeroed element (at least 16 bytes).
    pub fn storage_usage<T: bytemuck::Pod>(&self, label: &str, data: &[T], extra: wgpu::BufferUsages) -> wgpu::Buffer {
        use wgpu::util::DeviceExt;
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let mut v;
        let min = std::mem::size_of::<T>().max(16);
        let contents = if bytes.len() < min || !bytes.len().is_multiple_of(4) {
            v = bytes.to_vec();
            v.resize(v.len().max(min).next_multiple_of(4), 0);
            &v[..]
        } else {
            bytes
        };
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST | extra,
        })
    }

    /// Zero-filled storage buffer of `bytes` bytes (at least 16).
    pub fn storage_zeroed(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(16).next_multiple_of(4),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Reads several (buffer, offset, bytes) ranges back in one submission.
    pub fn read_many(&self, ranges: &[(&wgpu::Buffer, u64, u64)]) -> Result<Vec<Vec<u8>>, SolverError> {
        let total: u64 = ranges.iter().map(|r| r.2.next_multiple_of(4)).sum();
        if total == 0 {
            return Ok(ranges.iter().map(|_| Vec::new()).collect());
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: total,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        let mut at = 0u64;
        for (b, off, len) in ranges {
            let len4 = len.next_multiple_of(4);
            if len4 > 0 {
                enc.copy_buffer_to_buffer(b, *off, &staging, at, len4);
            }
            at += len4;
        }
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(gpu_err)?;
        rx.recv().map_err(gpu_err)?.map_err(gpu_err)?;
        let view = slice.get_mapped_range().map_err(gpu_err)?;
        let mut out = Vec::with_capacity(ranges.len());
        let mut at = 0usize;
        for (_, _, len) in ranges {
            out.push(view[at..at + *len as usize].to_vec());
            at += len.next_multiple_of(4) as usize;
        }
        drop(view);
        staging.unmap();
        Ok(out)
    }

    /// Reads a whole buffer prefix of `count` elements of T.
    pub fn read<T: bytemuck::Pod>(&self, buf: &wgpu::Buffer, count: usize) -> Result<Vec<T>, SolverError> {
        let bytes = (count * std::mem::size_of::<T>()) as u64;
        let v = self.read_many(&[(buf, 0, bytes)])?;
        Ok(bytemuck::pod_collect_to_vec(&v[0]))
    }
}

/// One kernel file compiled into pipelines (one per entry point) sharing one explicit bind-group
/// layout of `bindings` read-write storage buffers (binding k = k-th buffer given to [`Kernel::bind`]).
pub struct Kernel {
    pub name: &'static str,
    pub layout: wgpu::BindGroupLayout,
    pub pipelines: Vec<(&'static str, wgpu::ComputePipeline)>,
}

impl Kernel {
    /// Compiles a kernel file (with the common declarations and the laws prepended). Shader or
    /// pipeline errors come back as [`SolverError::Gpu`] naming the kernel.
    pub fn new(ctx: &GpuContext, name: &'static str, body: &str, entries: &[&'static str], bindings: u32) -> Result<Kernel, SolverError> {
        let dev = &ctx.device;
        let scope = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(name),
            source: wgpu::ShaderSource::Wgsl(kernel_source(body).into()),
        });
        let entries_l: Vec<wgpu::BindGroupLayoutEntry> = (0..bindings)
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: false },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(name),
            entries: &entries_l,
        });
        let pl = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(name),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipelines = entries
            .iter()
            .map(|e| {
                (
                    *e,
                    dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some(e),
                        layout: Some(&pl),
                        module: &module,
                        entry_point: Some(e),
                        compilation_options: Default::default(),
                        cache: None,
                    }),
                )
            })
            .collect();
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(SolverError::Gpu(format!("kernel shaders/{name}.wgsl: {err}")));
        }
        Ok(Kernel { name, layout, pipelines })
    }

    pub fn pipeline(&self, entry: &str) -> &wgpu::ComputePipeline {
        &self
            .pipelines
            .iter()
            .find(|(e, _)| *e == entry)
            .unwrap_or_else(|| panic!("{}: no entry {entry}", self.name))
            .1
    }

    /// Bind group with `buffers[k]` at binding k.
    pub fn bind(&self, ctx: &GpuContext, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(k, b)| wgpu::BindGroupEntry {
                binding: k as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.name),
            layout: &self.layout,
            entries: &entries,
        })
    }
}

/// Workgroups of `wg` threads covering `n` items.
pub fn groups(n: usize, wg: usize) -> u32 {
    n.div_ceil(wg) as u32
}
