//! Same seed, same build, same backend: bit-identical results, whatever the thread count.

use gpu_dem::lab::{compression, job};
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::Solver;
use gpu_dem::specimen::{self, SpecimenShape};

fn digest(s: &CpuSolver) -> Vec<u64> {
    let p = &s.sys.particles;
    let mut v: Vec<u64> = p.x.iter().chain(&p.y).chain(&p.vx).chain(&p.vy).chain(&p.w).map(|x| x.to_bits()).collect();
    for b in &s.sys.bonds {
        v.push(b.pb_fn.to_bits());
        v.push(b.pb_m.to_bits());
        v.push(b.cs_fs.to_bits());
        v.push(b.cb_intact as u64 | (b.pb_intact as u64) << 1);
    }
    v
}

#[test]
fn cpu_runs_are_bit_identical_across_runs_and_thread_counts() {
    let ls = load_scene("coX90wc10", &[], None).unwrap();
    let sp = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 2).unwrap();
    let mut sys = sp.system;
    compression::add_platens(&mut sys, 0.0);
    job::prepare_time_step(&ls, &mut sys).expect("time step");
    // a fast squeeze so bonds break within the few thousand steps
    sys.walls[compression::TOP_PLATEN].vy = -20.0;
    let finish = |mut s: CpuSolver| {
        let ev = s.take_break_events();
        (digest(&s), ev, s.wall_forces())
    };
    // `advance` from outside a pool: a team of `threads` threads with static shares
    let run = |threads| {
        let mut s = CpuSolver::with_threads(sys.clone(), Some(threads));
        s.advance(4000).unwrap();
        finish(s)
    };
    let (a, ea, fa) = run(1);
    let (b, eb, fb) = run(2);
    let (c, ec, fc) = run(2);
    let (d, ed, fd) = run(3);
    // single steps: the passes on rayon's pool, in tasks of rayon's choosing
    let mut s = CpuSolver::with_threads(sys.clone(), Some(2));
    for _ in 0..4000 {
        s.step().unwrap();
    }
    let (e, ee, fe) = finish(s);
    // `advance` from inside a pool's worker: on that pool
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let (f, ef, ff) = pool.install(|| {
        let mut s = CpuSolver::new(sys.clone());
        s.advance(4000).unwrap();
        finish(s)
    });
    assert!(!ea.is_empty(), "no bond broke: the test would not exercise breaks");
    for (name, (x, ex, fx)) in [
        ("2 threads", (&b, &eb, &fb)),
        ("2 threads again", (&c, &ec, &fc)),
        ("3 threads", (&d, &ed, &fd)),
        ("single steps on the pool", (&e, &ee, &fe)),
        ("advance inside a pool", (&f, &ef, &ff)),
    ] {
        assert_eq!(&a, x, "1 thread vs {name}: state");
        assert_eq!(&ea, ex, "1 thread vs {name}: break events");
        assert_eq!(&fa, fx, "1 thread vs {name}: wall forces");
    }
}
