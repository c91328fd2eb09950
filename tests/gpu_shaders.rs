//! Every shader file compiles and validates (naga, through wgpu shader-module and pipeline
//! creation on the device) with all its entry points. On a machine without an adapter the tests
//! print SKIP outside CI and fail in CI (CI=true).

use gpu_dem::solver::gpu::{self, GpuContext, Kernel};
use std::sync::{Arc, OnceLock};

fn ctx() -> Option<Arc<GpuContext>> {
    static C: OnceLock<Option<Arc<GpuContext>>> = OnceLock::new();
    C.get_or_init(gpu::open_device_for_tests).clone()
}

fn compile(name: &str) {
    let Some(c) = ctx() else { return };
    let (n, src, entries, bindings) = gpu::all_kernels().into_iter().find(|k| k.0 == name).expect("kernel listed");
    match Kernel::new(&c, n, src, entries, bindings) {
        Ok(k) => assert_eq!(k.pipelines.len(), entries.len()),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn adapter_report() {
    let Some(c) = ctx() else { return };
    let l = &c.limits;
    eprintln!(
        "{}; max_storage_buffer_binding_size {}, max_buffer_size {}, max_storage_buffers_per_shader_stage {}, max_compute_workgroups_per_dimension {}, SHADER_F64 {}",
        c.describe(),
        l.max_storage_buffer_binding_size,
        l.max_buffer_size,
        l.max_storage_buffers_per_shader_stage,
        l.max_compute_workgroups_per_dimension,
        c.adapter.features().contains(wgpu::Features::SHADER_F64)
    );
    // the device was opened with the limits the kernels need: 14 storage buffers in the contact
    // and integration kernels (the engine's check of the limit, src/solver/gpu/engine.rs)
    assert!(!c.info.name.is_empty(), "the adapter reports no name");
    assert!(l.max_storage_buffers_per_shader_stage >= 14, "{}", l.max_storage_buffers_per_shader_stage);
}

#[test]
fn shader_decide() {
    compile("decide");
}
#[test]
fn shader_grid() {
    compile("grid");
}
#[test]
fn shader_scan() {
    compile("scan");
}
#[test]
fn shader_contacts() {
    compile("contacts");
}
#[test]
fn shader_bonds() {
    compile("bonds");
}
#[test]
fn shader_integrate() {
    compile("integrate");
}
#[test]
fn shader_walls() {
    compile("walls");
}
#[test]
fn shader_watch() {
    compile("watch");
}
/// laws.wgsl (prepended to every kernel) with its probe entry point.
#[test]
fn shader_laws() {
    compile("laws");
}

/// Every shaders/*.wgsl file is covered by a test above (common.wgsl and laws.wgsl are
/// prepended to each kernel, laws_probe.wgsl is the laws kernel).
#[test]
fn every_shader_file_is_listed() {
    let mut names: Vec<String> = std::fs::read_dir("shaders")
        .expect("run from the repo root")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    names.sort();
    let mut listed: Vec<String> = gpu::all_kernels()
        .iter()
        .map(|k| format!("{}.wgsl", k.0))
        .filter(|n| n != "laws.wgsl")
        .collect();
    listed.extend(["common.wgsl".to_string(), "laws.wgsl".to_string(), "laws_probe.wgsl".to_string()]);
    listed.sort();
    assert_eq!(names, listed);
}
