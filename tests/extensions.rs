//! The model extensions are scene parameters the engine honours (the diagnosis library switches
//! them on through `--set`).

use gpu_dem::lab::measure::apparent_modulus_gpa;
use gpu_dem::material::PAIR_NAMES;
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::specimen::{self, SpecimenShape};

fn spec(sets: &[&str]) -> specimen::Specimen {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let ls = load_scene("coX90wc10", &sets, None).unwrap();
    specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 5).unwrap()
}

#[test]
fn volume_fraction_convention_places_fewer_wc_particles() {
    let a = spec(&[]);
    let b = spec(&["count_convention=Volume"]);
    let (na, nb) = (a.stats.particles_by_kind["WC"], b.stats.particles_by_kind["WC"]);
    // paper: 10/70 = 14.3% of particles; volume: (10/15.63) / (63/8.9 + 10/15.63) = 8.3%
    assert!((na as f64 / a.stats.particles as f64 - 0.1429).abs() < 0.002);
    assert!((nb as f64 / b.stats.particles as f64 - 0.0829).abs() < 0.003, "{nb}");
}

#[test]
fn additive_porosity_grows_with_additive_content() {
    let a = spec(&[]);
    let b = spec(&["extensions.additive_porosity_per_wt.wc=0.004"]);
    // +0.04 porosity at 10 wt% WC: about 4% fewer particles
    let drop = 1.0 - b.stats.particles as f64 / a.stats.particles as f64;
    assert!(drop > 0.025 && drop < 0.06, "particle drop {drop}");
    assert!(b.stats.porosity > a.stats.porosity + 0.02, "{} vs {}", b.stats.porosity, a.stats.porosity);
    // vacancies are cut into the same packing: every particle kept sits where it sat without them,
    // and the vacancies of a smaller porosity are a subset of those of a larger one
    let c = spec(&["extensions.additive_porosity_per_wt.wc=0.002"]);
    let key = |sp: &specimen::Specimen| -> std::collections::BTreeSet<(u64, u64)> {
        let p = &sp.system.particles;
        (0..p.len()).map(|i| (p.x[i].to_bits(), p.y[i].to_bits())).collect()
    };
    let (ka, kb, kc) = (key(&a), key(&b), key(&c));
    assert!(kb.is_subset(&kc) && kc.is_subset(&ka), "nested vacancies");
    assert!(kb.len() < kc.len() && kc.len() < ka.len());
    // the vacancies, cut after the floater deletion, leave particles with fewer than 3 bonds:
    // the specimen says how many (counted here from the bond list)
    let under = |sp: &specimen::Specimen| {
        let mut n = vec![0usize; sp.system.particles.len()];
        for b in &sp.system.bonds {
            n[b.i as usize] += 1;
            n[b.j as usize] += 1;
        }
        (n.iter().filter(|&&k| k < 3).count(), n.iter().filter(|&&k| k == 0).count())
    };
    for sp in [&a, &b, &c] {
        assert_eq!((sp.stats.particles_under_3_bonds, sp.stats.unbonded_particles), under(sp));
    }
    eprintln!(
        "under 3 bonds: {} / {} / {} (porosity 0, 0.002, 0.004 per wt%); unbonded {} / {} / {}",
        a.stats.particles_under_3_bonds,
        c.stats.particles_under_3_bonds,
        b.stats.particles_under_3_bonds,
        a.stats.unbonded_particles,
        c.stats.unbonded_particles,
        b.stats.unbonded_particles
    );
    assert!(b.stats.particles_under_3_bonds > a.stats.particles_under_3_bonds);
}

#[test]
fn weak_interface_scales_strengths_of_bonds_touching_wc() {
    let a = spec(&[]);
    let b = spec(&["extensions.interface_strength_factor.wc=0.5"]);
    assert_eq!(a.system.bonds.len(), b.system.bonds.len());
    for (k, (pa, pb)) in a.system.bond_params.iter().zip(&b.system.bond_params).enumerate() {
        let name = PAIR_NAMES[a.system.bonds[k].pair as usize];
        let f = if name.contains("WC") { 0.5 } else { 1.0 };
        assert!((pb.cb_normal_n - f * pa.cb_normal_n).abs() <= 1e-9 * pa.cb_normal_n, "{name}");
        assert!((pb.pb_normal_strength_pa - f * pa.pb_normal_strength_pa).abs() <= 1e-6, "{name}");
        assert_eq!(pb.kn, pa.kn, "stiffness untouched");
    }
}

#[test]
fn additive_clustering_raises_wc_wc_contacts() {
    let a = spec(&[]);
    let b = spec(&["extensions.additive_cluster_size=8"]);
    assert_eq!(a.stats.particles_by_kind["WC"], b.stats.particles_by_kind["WC"]);
    let (fa, fb) = (a.stats.bond_fraction_by_pair["WC-WC"], b.stats.bond_fraction_by_pair["WC-WC"]);
    assert!(fb > 2.0 * fa, "WC-WC bond fraction {fb} with clusters vs {fa} random");
    // mean size of the WC clusters (connected WC-WC components): about 1 at random, grows with s
    let mean_cluster = |sp: &specimen::Specimen| {
        let sys = &sp.system;
        let n = sys.particles.len();
        let mut root: Vec<usize> = (0..n).collect();
        fn find(r: &mut [usize], i: usize) -> usize {
            let mut i = i;
            while r[i] != i {
                r[i] = r[r[i]];
                i = r[i];
            }
            i
        }
        for b in sys.bonds.iter().filter(|b| PAIR_NAMES[b.pair as usize] == "WC-WC") {
            let (x, y) = (find(&mut root, b.i as usize), find(&mut root, b.j as usize));
            root[x.max(y)] = x.min(y);
        }
        let wc: Vec<usize> = (0..n).filter(|&i| PAIR_NAMES[b_kind_pair(sys, i)] == "WC-WC").collect();
        let roots: std::collections::BTreeSet<usize> = wc.iter().map(|&i| find(&mut root, i)).collect();
        wc.len() as f64 / roots.len() as f64
    };
    fn b_kind_pair(sys: &gpu_dem::state::System, i: usize) -> usize {
        // pair index of a particle with itself: WC-WC for WC particles
        let k = gpu_dem::material::Kind::from_index(sys.particles.kind[i]);
        gpu_dem::material::pair_index(k, k)
    }
    let (ma, mb) = (mean_cluster(&a), mean_cluster(&b));
    assert!(ma < 2.0 && mb > 3.0 * ma, "mean WC cluster size {ma} random, {mb} with s = 8");
}

#[test]
fn clustering_is_continuous_at_size_one() {
    // clusters of target size 1 (s < 1.25) are the random replacement, particle for particle
    let a = spec(&[]);
    let b = spec(&["extensions.additive_cluster_size=1.2"]);
    assert_eq!(a.system.particles.kind, b.system.particles.kind);
}

#[test]
fn machine_compliance_lowers_apparent_modulus_only() {
    assert_eq!(apparent_modulus_gpa(14.0, 0.0), 14.0);
    let e = apparent_modulus_gpa(14.0, 0.01);
    assert!((1.0 / e - (1.0 / 14.0 + 0.01)).abs() < 1e-12);
}

/// `matrix-friction` scales every particle's friction (so every contact's) by 1 + c wt%, on the
/// same packing and bonds; the reused-specimen path of the calibration (apply_materials) gives
/// the same friction as a fresh build. `additive-rolling` gives the pairs touching WC their
/// coefficient and leaves Co-Co pairs without one.
#[test]
fn matrix_friction_and_rolling_resistance_reach_the_contacts() {
    let a = spec(&[]);
    let b = spec(&["extensions.matrix_friction_per_wt.wc=0.05"]);
    assert_eq!(a.system.particles.x, b.system.particles.x);
    assert_eq!(a.system.bonds.len(), b.system.bonds.len());
    for i in 0..a.system.particles.len() {
        assert_eq!(b.system.particles.friction[i], a.system.particles.friction[i] * 1.5);
    }
    for (pa, pb) in a.system.bond_params.iter().zip(&b.system.bond_params) {
        assert_eq!(pb.mu, pa.mu * 1.5);
        assert_eq!((pb.kn, pb.cb_normal_n), (pa.kn, pa.cb_normal_n));
    }
    let ls = load_scene("coX90wc10", &["extensions.matrix_friction_per_wt.wc=0.05".to_string()], None).unwrap();
    let mut sys = a.system.clone();
    gpu_dem::calibrate::eval::apply_materials(&mut sys, &ls);
    assert_eq!(sys.particles.friction, b.system.particles.friction);
    // nothing without additive
    let ls0 = load_scene("coX100", &["extensions.matrix_friction_per_wt.wc=0.05".to_string()], None).unwrap();
    assert_eq!(specimen::friction_factor(&ls0), 1.0);

    let c = spec(&["extensions.additive_rolling_resistance.wc=0.3"]);
    assert_eq!(c.system.settings.rolling_mu, [0.0, 0.3, 0.0]);
    let p = &c.system.particles;
    let mut touching = 0;
    for (bd, bp) in c.system.bonds.iter().zip(&c.system.bond_params) {
        let wc = p.kind[bd.i as usize] == 1 || p.kind[bd.j as usize] == 1;
        assert_eq!(bp.rolling_mu, if wc { 0.3 } else { 0.0 });
        touching += wc as usize;
        assert!(bp.kr > 0.0 && bp.r_bar_m > 0.0);
    }
    assert!(touching > 0);
    assert!(a.system.bond_params.iter().all(|bp| bp.rolling_mu == 0.0));
}
