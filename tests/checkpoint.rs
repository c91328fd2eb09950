//! Checkpoints of long runs (CPU path): a run interrupted after a checkpoint and resumed from it
//! gives the uninterrupted run's curve, break events, snapshots and results bit for bit; a resume
//! that does not belong to the checkpoint, a damaged file and bad flags are refused with the
//! field or file named.

use gpu_dem::lab::checkpoint::Checkpoint;
use gpu_dem::lab::job::{self, CheckpointSettings, JobOutput, Measured, Test};
use gpu_dem::scene::{load_scene, LoadedScene, Resolution};
use gpu_dem::state::System;

/// The unlimited density scaling of the tests' small specimens: a 2.8 times longer step than the
/// scenes' default limit gives, and the WC particles' scaled masses still differ from their real
/// ones (the state a checkpoint has to restore either way).
const UNLIMITED_SCALING: &str = gpu_dem::calibrate::eval::UNLIMITED_DENSITY_SCALING;

fn scene(test: Test) -> LoadedScene {
    let mut sets: Vec<String> = match test {
        // to 0.15 mm with the whole test's ramp: past the first bond breaks (at 0.07-0.09 mm)
        Test::Bending => vec!["bending.max_deflection_m=1.5e-4".into(), "bending.ramp_travel_m=3e-5".into()],
        Test::Compression => vec!["compression.max_strain=0.012".into(), "compression.ramp_strain=0.004".into()],
    };
    sets.push(UNLIMITED_SCALING.into());
    load_scene("coX90wc10", &sets, None).unwrap()
}

fn bits(s: &System) -> Vec<u64> {
    let p = &s.particles;
    let mut v: Vec<u64> = [&p.x, &p.y, &p.vx, &p.vy, &p.w, &p.fx, &p.fy]
        .iter()
        .flat_map(|a| a.iter().map(|x| x.to_bits()))
        .collect();
    v.extend(
        s.bonds
            .iter()
            .flat_map(|b| [b.cs_fs.to_bits(), b.pb_fn.to_bits(), b.pb_m.to_bits(), b.cb_intact as u64, b.pb_intact as u64]),
    );
    v.extend(
        s.walls
            .iter()
            .flat_map(|w| [w.position()[0].to_bits(), w.position()[1].to_bits(), w.vy.to_bits()]),
    );
    v.push(s.step);
    v.push(s.time_s.to_bits());
    v
}

fn measured_bits(o: &JobOutput) -> [u64; 2] {
    match &o.measured {
        Measured::Bending(b) => [b.trs_mpa.to_bits(), b.e_gpa.to_bits()],
        Measured::Compression(c) => [c.ucs_mpa.to_bits(), c.e_gpa.to_bits()],
    }
}

/// Runs `test` on coarse coX90wc10 three ways: straight through on the ordinary CPU path; with
/// checkpoints, stopped at the first one past half-way between the first bond break and the end
/// (an interrupted run); and resumed from that checkpoint. Checks the resumed run against the
/// straight one, and that a resume which does not belong to the checkpoint is refused.
fn interrupted_and_resumed(test: Test, dir: &std::path::Path) {
    let ls = scene(test);
    let solver =
        |sys: System| -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> { Ok(Box::new(gpu_dem::solver::cpu::CpuSolver::new(sys))) };
    let straight = job::run_job(&ls, test, Resolution::Coarse, 1, &solver, true).unwrap();
    let c = &straight.run.curve;
    let first_break = c.iter().find(|s| s.broken > 0).expect("a bond breaks").step - c[0].step;
    let (first, total) = (first_break, c.last().unwrap().step - c[0].step);
    // a checkpoint every eighth of the span from the first break to the end, the run stopped at
    // the first one past half-way between them (the resumed run writes more of its own)
    let every = ((total - first) / 8).max(c[1].step - c[0].step);
    let stop_after = ((first + total) / 2).div_ceil(every) as usize;
    let path = dir.join("checkpoint.bin");
    let mut ck = CheckpointSettings {
        path: path.clone(),
        every_steps: Some(every),
        resume: false,
        stop_after: Some(stop_after),
    };
    assert!(job::run_job_checkpointed(&ls, test, Resolution::Coarse, 1, true, &ck).unwrap().is_none());
    let saved = Checkpoint::read(&path).unwrap();
    let at = saved.header.step;
    let total = straight.run.curve.last().unwrap().step;
    assert!(at > 0 && at < total, "checkpoint at step {at} of {total}");
    assert!(
        !saved.loading.events.is_empty(),
        "no bond had broken by the checkpoint (step {at}): the test would not check the events"
    );
    assert_eq!(saved.header.every_steps, every);

    // a resume with another seed is refused, naming the field, and the checkpoint stays
    ck.resume = true;
    let e = job::run_job_checkpointed(&ls, test, Resolution::Coarse, 2, true, &ck)
        .err()
        .expect("another seed must be refused")
        .to_string();
    assert!(e.contains("seed is 1 there and 2 for this command") && e.contains("checkpoint.bin"), "{e}");
    // so is one with another scene value
    let mut other = scene(test);
    other.scene.solver.damping = 0.69;
    let e = job::run_job_checkpointed(&other, test, Resolution::Coarse, 1, true, &ck)
        .err()
        .expect("another scene must be refused")
        .to_string();
    assert!(e.contains("scene_hash"), "{e}");
    assert!(path.exists());

    // resumed without an interval: the checkpoint's own, so it goes on writing them
    ck.every_steps = None;
    let (resumed, from) = job::run_job_checkpointed(&ls, test, Resolution::Coarse, 1, true, &ck)
        .unwrap()
        .expect("the resumed run ends");
    let from = from.expect("resumed");
    assert_eq!(from.at_step, at);
    let last = Checkpoint::read(&path).unwrap();
    assert!(last.header.step > at, "the resumed run wrote no checkpoint of its own");
    assert_eq!(last.header.every_steps, every);
    let curve = |o: &JobOutput| {
        o.run
            .curve
            .iter()
            .map(|c| {
                (
                    c.step,
                    c.time_s.to_bits(),
                    c.travel_m.to_bits(),
                    c.displacement_m.to_bits(),
                    c.force_n.to_bits(),
                    c.broken,
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(curve(&resumed), curve(&straight), "{test:?}: the resumed curve left the straight one");
    assert_eq!(resumed.run.events, straight.run.events);
    assert_eq!(resumed.run.peak_index, straight.run.peak_index);
    assert_eq!(resumed.run.stop, straight.run.stop);
    assert_eq!(resumed.run.steps, straight.run.steps);
    assert!(
        bits(&resumed.run.peak_system) == bits(&straight.run.peak_system),
        "{test:?}: the peak snapshot differs"
    );
    assert!(
        bits(&resumed.run.end_system) == bits(&straight.run.end_system),
        "{test:?}: the end state differs"
    );
    assert_eq!(measured_bits(&resumed), measured_bits(&straight));
}

#[test]
fn a_resumed_run_is_the_uninterrupted_run_bit_for_bit() {
    let base = std::env::temp_dir().join(format!("gpu-dem-checkpoint-{}", std::process::id()));
    let (b, c) = (base.join("bending"), base.join("compression"));
    std::thread::scope(|s| {
        let h = s.spawn(|| interrupted_and_resumed(Test::Compression, &c));
        interrupted_and_resumed(Test::Bending, &b);
        h.join().unwrap();
    });
    let _ = std::fs::remove_dir_all(&base);
}

/// A damaged checkpoint is refused with the file named and what is wrong with it.
#[test]
fn a_damaged_checkpoint_is_refused() {
    let ls = scene(Test::Compression);
    let dir = std::env::temp_dir().join(format!("gpu-dem-checkpoint-bad-{}", std::process::id()));
    let path = dir.join("checkpoint.bin");
    let ck = CheckpointSettings {
        path: path.clone(),
        every_steps: Some(500),
        resume: false,
        stop_after: Some(1),
    };
    assert!(job::run_job_checkpointed(&ls, Test::Compression, Resolution::Coarse, 1, true, &ck)
        .unwrap()
        .is_none());
    let bytes = std::fs::read(&path).unwrap();
    // the file round-trips
    let read = Checkpoint::from_bytes(&bytes).unwrap();
    assert_eq!(read.to_bytes(), bytes);
    let resume = CheckpointSettings { resume: true, ..ck.clone() };
    // cut short, or one bit flipped in a value
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x10;
    for bad in [bytes[..bytes.len() / 2].to_vec(), flipped] {
        std::fs::write(&path, &bad).unwrap();
        let e = job::run_job_checkpointed(&ls, Test::Compression, Resolution::Coarse, 1, true, &resume)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("checkpoint.bin") && e.contains("damaged or cut short"), "{e}");
    }
    // not a checkpoint
    std::fs::write(&path, b"(name: \"x\")").unwrap();
    let e = job::run_job_checkpointed(&ls, Test::Compression, Resolution::Coarse, 1, true, &resume)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not a gpu-dem checkpoint"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The command's checkpoint flags: --resume needs the run's folder and its checkpoint, a fresh
/// run does not overwrite a checkpoint, checkpoints are the CPU path's.
#[test]
fn checkpoint_flags_are_checked() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-checkpoint-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["compression", "--scene", "coX100", "--resolution", "coarse", "--quiet"];
        args.extend_from_slice(extra);
        let o = std::process::Command::new(crate::common::gpu_dem_exe()).args(&args).output().unwrap();
        (o.status.success(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (ok, e) = run(&["--resume"]);
    assert!(!ok && e.contains("--resume: give --out DIR"), "{e}");
    let (ok, e) = run(&["--resume", "--out", d]);
    assert!(!ok && e.contains("checkpoint.bin does not exist"), "{e}");
    let (ok, e) = run(&["--checkpoint-every", "0", "--out", d]);
    assert!(!ok && e.contains("at least 1 step"), "{e}");
    let (ok, e) = run(&["--checkpoint-every", "100", "--backend", "gpu", "--out", d]);
    assert!(!ok && e.contains("CPU path only"), "{e}");
    std::fs::write(dir.join("checkpoint.bin"), b"x").unwrap();
    let (ok, e) = run(&["--checkpoint-every", "100", "--out", d]);
    assert!(!ok && e.contains("exists: add --resume"), "{e}");
    assert!(!dir.join("result.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The command itself, across processes: a run killed after its first checkpoint and resumed by
/// the same command with `--resume` writes the straight run's curve, break events and results,
/// and leaves no checkpoint or temporary file behind.
#[test]
fn the_command_resumes_a_killed_run() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-checkpoint-kill-{}", std::process::id()));
    let (a, b) = (dir.join("straight"), dir.join("killed"));
    let args = |out: &std::path::Path, extra: &[&str]| {
        let mut v: Vec<String> = ["compression", "--scene", "coX90wc10", "--resolution", "coarse", "--backend", "cpu", "--quiet"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(
            [
                "--set",
                "compression.max_strain=0.012",
                "--set",
                "compression.ramp_strain=0.004",
                "--set",
                UNLIMITED_SCALING,
            ]
            .iter()
            .map(|s| s.to_string()),
        );
        v.extend(["--out".to_string(), out.display().to_string()]);
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let exe = crate::common::gpu_dem_exe();
    // the straight run goes into a folder an earlier run with --vtk used: its result.json and
    // VTK files do not survive beside the new set
    std::fs::create_dir_all(&a).unwrap();
    for f in ["result.json", "particles_peak.vtk", "bonds_end.vtk"] {
        std::fs::write(a.join(f), b"an earlier run").unwrap();
    }
    let straight = std::process::Command::new(&exe).args(args(&a, &[])).output().unwrap();
    assert!(straight.status.success(), "{}", String::from_utf8_lossy(&straight.stderr));
    assert!(
        !a.join("particles_peak.vtk").exists() && !a.join("bonds_end.vtk").exists(),
        "an earlier run's VTK file is left"
    );
    let mut child = std::process::Command::new(&exe)
        .args(args(&b, &["--checkpoint-every", "1000"]))
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !b.join("checkpoint.bin").exists() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint written");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        !b.join("result.json").exists(),
        "the run finished before it was killed: the test checked no resume"
    );
    // resumed without --quiet, its stderr a pipe: progress lines name the resume and each checkpoint
    let mut resume_args = args(&b, &["--checkpoint-every", "1000", "--resume", "--log-every", "0.000001"]);
    resume_args.retain(|a| a != "--quiet");
    let resumed = std::process::Command::new(&exe).args(resume_args).output().unwrap();
    let log = String::from_utf8_lossy(&resumed.stderr).to_string();
    assert!(resumed.status.success(), "{log}");
    assert!(
        log.lines()
            .any(|l| l.contains("compression coX90wc10: resumed from ") && l.contains(" at step ")),
        "{log}"
    );
    assert!(log.lines().any(|l| l.contains("compression coX90wc10: checkpoint at step ")), "{log}");
    for f in ["curve.csv", "broken_bonds.csv", "crack_end.png"] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs after the resume"
        );
    }
    let ja: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join("result.json")).unwrap()).unwrap();
    let jb: serde_json::Value = serde_json::from_slice(&std::fs::read(b.join("result.json")).unwrap()).unwrap();
    for k in ["ucs_mpa", "e_gpa", "peak_force_n", "broken_bonds", "steps", "energy"] {
        assert_eq!(ja[k], jb[k], "{k}");
    }
    assert!(jb["checkpoint"]["resumed"]["at_step"].as_u64().unwrap() > 0);
    // the gauge on the block reads less shortening than the platen travels (the platen contacts'
    // compliance): strain_at_peak is the gauge's, travel_at_peak_m the platen's
    let (travel, strain) = (ja["travel_at_peak_m"].as_f64().unwrap(), ja["strain_at_peak"].as_f64().unwrap());
    assert!(
        travel > 0.0 && strain > 0.0 && strain * 6e-3 < travel,
        "gauge strain {strain}, platen travel {travel} m"
    );
    assert!(jb["energy"]["peak"]["wall_work_j"].as_f64().unwrap() > 0.0, "{}", jb["energy"]);
    let left: Vec<_> = std::fs::read_dir(&b)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.contains("checkpoint"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
