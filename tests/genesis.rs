//! Specimen genesis: Table 1 counts under the paper convention, porosity, no floaters, bond
//! fractions of random replacement, determinism.

use crate::common;
use common::*;
use gpu_dem::material::{Composition, CountConvention};
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::specimen::{self, SpecimenShape};

#[test]
fn paper_convention_reproduces_table_1_counts() {
    let t = table();
    for (wc, expected) in [(10.0, 12_550), (5.0, 6_275), (3.0, 3_765)] {
        let c = Composition {
            cox_wt: 100.0 - wc,
            wc_wt: wc,
            ni_wt: 0.0,
        };
        let n = c.counts(87_852, CountConvention::Paper, &t);
        assert_eq!(n[1], expected, "{wc} wt% WC");
    }
    // the volume convention corrects for density: WC (15.63 g/cm3) takes fewer particles
    let c = Composition {
        cox_wt: 90.0,
        wc_wt: 10.0,
        ni_wt: 0.0,
    };
    let v = c.counts(87_852, CountConvention::Volume, &t);
    let expected = (10.0 / 15630.0) / (0.7 * 90.0 / 8900.0 + 10.0 / 15630.0);
    assert!((v[1] as f64 / 87_852.0 - expected).abs() < 1e-4);
    assert!(v[1] < 12_550);
}

#[test]
fn coarse_specimen_porosity_floaters_and_bond_fractions() {
    let ls = load_scene("coX90wc10", &[], None).unwrap();
    let sp = specimen::build(&ls, SpecimenShape::Bending, Resolution::Coarse, 7).unwrap();
    let st = &sp.stats;
    // porosity near the target (the packing is balanced at the target before floaters go)
    assert!((st.porosity - 0.08).abs() < 0.01, "porosity {}", st.porosity);
    assert!(st.unbalanced_force_ratio < 1e-3, "unbalanced force ratio {}", st.unbalanced_force_ratio);
    // every particle has at least 3 contacts, counting the box walls it was packed against
    let sys = &sp.system;
    let p = &sys.particles;
    let mut cnt = vec![0usize; p.len()];
    for b in &sys.bonds {
        cnt[b.i as usize] += 1;
        cnt[b.j as usize] += 1;
    }
    let (w, h) = (ls.scene.bending.length_m, ls.scene.bending.height_m);
    let tol = 0.1 * p.radius.iter().cloned().fold(f64::INFINITY, f64::min);
    for (i, &ci) in cnt.iter().enumerate() {
        let r = p.radius[i];
        let walls = [p.y[i] - r < tol, h - p.y[i] - r < tol, p.x[i] - r < tol, w - p.x[i] - r < tol];
        let c = ci + walls.iter().filter(|x| **x).count();
        assert!(c >= 3, "particle {i} has {c} contacts: a floater");
    }
    // additive count by the paper convention, bond fractions of random replacement
    let n = st.particles as f64;
    let nwc = st.particles_by_kind["WC"] as f64;
    assert_eq!(st.particles_by_kind["WC"], (0.10 / 0.70 * n).round() as usize);
    let q = nwc / n;
    let ww = st.bond_fraction_by_pair["WC-WC"];
    let cw = st.bond_fraction_by_pair["Co-WC"];
    let nb = st.bonds as f64;
    // binomial standard deviations at this bond count, 4 sigma
    assert!(
        (ww - q * q).abs() < 4.0 * (q * q * (1.0 - q * q) / nb).sqrt() + 0.002,
        "WC-WC {ww} vs {}",
        q * q
    );
    let e = 2.0 * q * (1.0 - q);
    assert!((cw - e).abs() < 4.0 * (e * (1.0 - e) / nb).sqrt() + 0.005, "Co-WC {cw} vs {e}");
    // the paper's coordination is 5.6; the jittered-lattice genesis gets close
    assert!(st.coordination > 5.0 && st.coordination < 6.0, "coordination {}", st.coordination);
}

#[test]
fn genesis_is_deterministic() {
    let ls = load_scene("coX90wc10", &[], None).unwrap();
    let a = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 3).unwrap();
    let b = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 3).unwrap();
    let c = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 4).unwrap();
    let bits = |s: &specimen::Specimen| -> Vec<u64> {
        s.system
            .particles
            .x
            .iter()
            .chain(&s.system.particles.y)
            .chain(&s.system.particles.radius)
            .map(|v| v.to_bits())
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.system.particles.kind, b.system.particles.kind);
    assert_eq!(a.stats, b.stats);
    assert_ne!(bits(&a), bits(&c));
    let _ = rel;
}
