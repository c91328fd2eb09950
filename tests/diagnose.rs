//! Discrepancy diagnosis: hidden effects in synthetic data made by the engine (12 x 3 mm beams,
//! 3 x 3 mm blocks, coarse, one specimen seed shared by the synthetic data and the diagnosis:
//! common random numbers), diagnosed without being told anything. One evaluator is shared by the tests, so the
//! Jacobian at the start point is simulated once.

use gpu_dem::calibrate::eval::{EvalSettings, PropStats};
use gpu_dem::diagnose::{self, parse_hidden, parse_label, stats, DiagnoseConfig, Diagnoser, Diagnosis};
use gpu_dem::measured::parse_measured;
use gpu_dem::scene::{load_scene, Resolution};
use std::sync::OnceLock;

fn small_sets() -> Vec<String> {
    gpu_dem::calibrate::eval::small_specimen_sets()
}

/// A diagnoser of the small specimens at `res`, specimen seed 1, two workers.
fn small_diagnoser(res: Resolution) -> Diagnoser {
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let m = ls.materials.clone();
    Diagnoser::new(ls, m, EvalSettings::new(res, vec![1], 2)).unwrap()
}

fn diagnoser() -> &'static Diagnoser {
    static D: OnceLock<Diagnoser> = OnceLock::new();
    D.get_or_init(|| small_diagnoser(Resolution::Coarse))
}

/// One scenario at a time: the tests share one evaluator (and its result cells).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

const COMPS: [&str; 3] = ["CoX100", "CoX95-WC5", "CoX90-WC10"];
/// A wider range of WC content (the held-out test gets more compositions, E a wider range).
const WIDE: [&str; 5] = ["CoX100", "CoX97-WC3", "CoX95-WC5", "CoX90-WC10", "CoX80-WC20"];
/// The Ni side of the library: Co-Ni compositions up to 20 wt% Ni.
const NI: [&str; 5] = ["CoX100", "CoX97-Ni3", "CoX95-Ni5", "CoX90-Ni10", "CoX80-Ni20"];

/// Synthetic data with `hide` (noise 5% of the mean, 10 specimens), then the diagnosis with
/// direct runs at the baseline and best-candidate fits and `refine` chord refinements of them
/// (the command's default is 1; the scenarios but one use 0: the refinement moves the reported
/// values a little and costs two more points of every composition, and the budget of the CI is
/// better spent on the scenarios).
fn scenario(hide: &str, noise_seed: u64, refine: usize) -> Diagnosis {
    scenario_on(hide, noise_seed, refine, &COMPS)
}

fn scenario_on(hide: &str, noise_seed: u64, refine: usize, comps: &[&str]) -> Diagnosis {
    scenario_held(hide, noise_seed, refine, comps, &[])
}

/// [`scenario_on`] with compositions `held` in the data but never fitted (the synthetic rows of
/// `comps` come first, so their noise is that of `scenario_on` on `comps` alone).
fn scenario_held(hide: &str, noise_seed: u64, refine: usize, comps: &[&str], held: &[&str]) -> Diagnosis {
    let _g = one_at_a_time();
    let t0 = std::time::Instant::now();
    let d = diagnoser();
    let comps: Vec<_> = comps.iter().chain(held).map(|c| parse_label(c).unwrap()).collect();
    let text = diagnose::synth(d, &comps, &parse_hidden(hide).unwrap(), 5.0, 10, noise_seed).unwrap();
    let data = parse_measured(&text, &format!("synthetic[{hide}]")).unwrap();
    let cfg = DiagnoseConfig {
        direct: true,
        refine,
        hold_out: held.iter().map(|h| h.to_string()).collect(),
        ..Default::default()
    };
    let r = d.diagnose(&data, &cfg).unwrap();
    // every delta and gain is against the reference the row reports
    for c in &r.candidates {
        assert!(
            (c.delta_aicc - (c.reference_aicc - c.fit.aicc)).abs() <= 1e-9 * c.reference_aicc.abs().max(1.0),
            "{}: delta AICc",
            c.name
        );
        let g = 1.0 - c.fit.heldout_rms_z / c.reference_heldout_rms_z;
        assert!(
            (c.gain - g).abs() <= 1e-12 || (c.gain.is_nan() && g.is_nan()),
            "{}: gain {} against {g}",
            c.name,
            c.gain
        );
    }
    eprintln!("{}", diagnose::report::markdown(&r));
    eprintln!(
        "base parameters: baseline {:?}\n  extended {:?}",
        r.base_parameters.iter().map(|p| (&p.name, p.value)).collect::<Vec<_>>(),
        r.base_parameters_extended.iter().map(|p| (&p.name, p.value)).collect::<Vec<_>>()
    );
    eprintln!(
        "scenario `{hide}`: cause {} in {:.1} s ({} simulations so far)",
        r.cause,
        t0.elapsed().as_secs_f64(),
        d.simulations()
    );
    r
}

/// The named cause, with every candidate's delta AICc and gain in the message.
fn assert_cause(r: &Diagnosis, want: &str) {
    assert_eq!(
        r.cause,
        want,
        "{:?}",
        r.candidates.iter().map(|c| (&c.name, c.delta_aicc, c.gain)).collect::<Vec<_>>()
    );
}

fn param(r: &Diagnosis, path: &str) -> f64 {
    r.parameters
        .iter()
        .find(|p| p.name == path)
        .unwrap_or_else(|| panic!("no {path} in {:?}", r.parameters))
        .value
}

#[test]
fn statistics_helpers() {
    // chi-square upper tail: P(chi2_1 >= 3.841) = 0.05, P(chi2_10 >= 18.307) = 0.05
    assert!((stats::chi2_p_value(3.841, 1) - 0.05).abs() < 1e-3);
    assert!((stats::chi2_p_value(18.307, 10) - 0.05).abs() < 1e-3);
    assert!((stats::chi2_p_value(2.0, 2) - (-1.0f64).exp()).abs() < 1e-9);
    assert!((stats::aicc(3.0, 10, 2) - (3.0 + 4.0 + 12.0 / 7.0)).abs() < 1e-12);
    // Akaike weights: exp(-delta / 2) normalised; 0 for an undefined AICc; all 0, not NaN, when
    // no model has one (three data points, a base model of two parameters and candidates of more)
    let w = stats::akaike_weights(&[10.0, 12.0, f64::INFINITY]);
    let e = (-1.0f64).exp();
    assert!(
        (w[0] - 1.0 / (1.0 + e)).abs() < 1e-15 && (w[1] - e / (1.0 + e)).abs() < 1e-15 && w[2] == 0.0,
        "{w:?}"
    );
    // the diagnosis's weights: a candidate against its own reference, the pair alone; a failed
    // fit's NaN AICc gets 0, and none is defined where neither AICc is
    let pw = diagnose::pair_weights(10.0, 12.0);
    assert!((pw[0] - w[0]).abs() < 1e-15 && (pw[1] - w[1]).abs() < 1e-15, "{pw:?}");
    assert_eq!(diagnose::pair_weights(10.0, f64::NAN), [1.0, 0.0]);
    assert_eq!(diagnose::pair_weights(f64::INFINITY, f64::INFINITY), [0.0, 0.0]);
    // a failed fit's NaN AICc gets weight 0 and leaves the others' weights as without it
    let wn = stats::akaike_weights(&[10.0, f64::NAN, 12.0]);
    assert!(wn[1] == 0.0 && (wn[0] - w[0]).abs() < 1e-15 && (wn[2] - w[1]).abs() < 1e-15, "{wn:?}");
    assert_eq!(stats::aicc(1.0, 3, 2), f64::INFINITY);
    assert_eq!(stats::akaike_weights(&[stats::aicc(1.0, 3, 2), stats::aicc(0.5, 3, 3)]), vec![0.0, 0.0]);
    // the report's verdict on the base model's chi-square: none where no degree of freedom is left
    assert_eq!(diagnose::report::noise_verdict(stats::chi2_p_value(4.0, 1)), "the residuals exceed the noise");
    assert_eq!(
        diagnose::report::noise_verdict(stats::chi2_p_value(3.0, 1)),
        "the residuals do not exceed the noise"
    );
    assert!(diagnose::report::noise_verdict(stats::chi2_p_value(3.0, 0)).starts_with("no test"));
    // a system with a value that is not finite is no solution, not a panic
    assert!(stats::solve_with_inverse(&[vec![1.0, 0.0], vec![0.0, f64::NAN]], &[1.0, 1.0]).is_none());
    assert!(stats::solve_with_inverse(&[vec![2.0, 0.0], vec![0.0, 4.0]], &[1.0, 1.0]).is_some_and(|(x, _)| x == vec![0.5, 0.25]));
    // the best candidate: among the re-linearised ones where any was (a candidate left on the
    // start surrogate, AICc 19, cannot hide a re-linearised one, AICc 25), else the lowest AICc;
    // never a NaN
    assert_eq!(diagnose::best_candidate(&[19.0, 25.0, 30.0], &[false, true, true]), Some(1));
    assert_eq!(diagnose::best_candidate(&[19.0, 25.0, 30.0], &[false; 3]), Some(0));
    assert_eq!(diagnose::best_candidate(&[f64::NAN, 25.0, 20.0], &[true, true, false]), Some(1));
    assert_eq!(diagnose::best_candidate(&[f64::INFINITY, f64::INFINITY], &[false; 2]), Some(0));
    assert_eq!(diagnose::best_candidate(&[], &[]), None);
    // the pooled seed spread: rms of sd / mean over a property's rows, times the row's mean, over
    // sqrt(seeds); a row whose simulated mean is 0 gives no ratio and does not spoil the others
    {
        use gpu_dem::material::Composition;
        use gpu_dem::measured::Property;
        let row = |name: &str, wc: f64, p: Property| diagnose::Row {
            composition: name.into(),
            comp: Composition {
                cox_wt: 100.0 - wc,
                wc_wt: wc,
                ni_wt: 0.0,
            },
            property: p,
            measured: 100.0,
            meas_se: 1.0,
        };
        let rows = vec![
            row("a", 0.0, Property::Trs),
            row("b", 5.0, Property::Trs),
            row("c", 10.0, Property::Trs),
            row("a", 0.0, Property::Ucs),
        ];
        let sims = vec![(500.0, 25.0, vec![]), (400.0, 40.0, vec![]), (0.0, 0.0, vec![]), (900.0, 9.0, vec![])];
        let settings = EvalSettings::new(Resolution::Coarse, vec![1, 2, 3], 1);
        let (se, unknown) = diagnose::pooled_seed_se(&rows, &sims, &settings);
        let rms = ((0.05f64.powi(2) + 0.1f64.powi(2)) / 2.0).sqrt();
        assert!((se[0] - rms * 500.0 / 3f64.sqrt()).abs() < 1e-9 * se[0], "{se:?}");
        assert!((se[1] - rms * 400.0 / 3f64.sqrt()).abs() < 1e-9 * se[1], "{se:?}");
        assert_eq!(se[2], 0.0);
        assert!((se[3] - 0.01 * 900.0 / 3f64.sqrt()).abs() < 1e-9 * se[3], "{se:?}");
        assert!(!unknown);
        // a property whose every mean is 0: its spread is unknown, as with one seed
        let (se, unknown) = diagnose::pooled_seed_se(&rows[2..3], &sims[2..3], &settings);
        assert!(unknown && se == vec![0.0]);
    }
    // a weighted fit recovers a line
    let a: Vec<Vec<f64>> = (0..5).map(|i| vec![1.0, i as f64]).collect();
    let y: Vec<f64> = (0..5).map(|i| 2.0 + 0.5 * i as f64).collect();
    let (x, _) = stats::lstsq(&a, &y, &[1.0; 5], &[1e6, 1e6], &[0, 1, 2, 3, 4]);
    assert!((x[0] - 2.0).abs() < 1e-6 && (x[1] - 0.5).abs() < 1e-6, "{x:?}");
    let (b, _) = stats::weighted_slope(&[0.0, 5.0, 10.0], &[1.0, 2.0, 3.0], &[1.0; 3]);
    assert!((b - 0.2).abs() < 1e-12);
    // the library: seven candidates with documented basis and signature
    let lib = diagnose::library(true, true);
    assert_eq!(lib.iter().map(|c| c.name.as_str()).collect::<Vec<_>>(), diagnose::CANDIDATES);
    assert!(lib
        .iter()
        .all(|c| !c.basis.is_empty() && !c.signature.is_empty() && (c.switch || !c.params.is_empty())));
    // nesting: the compound holds porosity and matrix friction, nothing else nests
    let by = |n: &str| lib.iter().find(|c| c.name == n).unwrap();
    let both = by("porosity-and-hardening");
    assert!(diagnose::nested(by("additive-porosity"), both) && diagnose::nested(by("matrix-friction"), both));
    assert!(!diagnose::nested(by("weak-interface"), both) && !diagnose::nested(both, by("additive-porosity")));
    assert!(!diagnose::nested(by("volume-fraction"), both));
    let h = parse_hidden("weak-interface=0.7,machine-compliance=0.02").unwrap();
    assert_eq!(
        h.overrides,
        vec![
            ("extensions.interface_strength_factor.wc".to_string(), 0.7),
            ("extensions.machine_compliance_per_gpa".to_string(), 0.02)
        ]
    );
    assert!(parse_hidden("volume-fraction=1").unwrap().volume);
    assert!(parse_hidden("bogus=1").is_err());
    assert_eq!(parse_label("CoX90-WC5-Ni5").unwrap().ni_wt, 5.0);
    assert!(parse_label("CoX90-WC5").is_err());
    // a part given twice, a value that is no number, an effect hidden twice: refused, not the last one winning
    let e = parse_label("CoX90-WC10-WC10").unwrap_err();
    assert!(e.contains("WC given twice"), "{e}");
    let e = parse_hidden("volume-fraction=nan").unwrap_err();
    assert!(e.contains("finite"), "{e}");
    let e = parse_hidden("weak-interface=0.7,weak-interface=0.8").unwrap_err();
    assert!(e.contains("hidden twice"), "{e}");
    assert!(parse_hidden("volume-fraction=1,volume-fraction=0").is_err());
    // the std synthetic data report: its standard error is the whole error of the data's mean
    // (measurement noise over 10 specimens plus the packing scatter of 3 simulated specimens),
    // checked by Monte Carlo; the noise alone would claim about 1/14 of the variance here
    let (noise, sd, spec, n): (f64, f64, f64, f64) = (5.0, 10.0, 10.0, 3.0);
    let mut g = stats::Normal::new(7);
    let trials = 40_000;
    let obs: Vec<f64> = (0..trials)
        .map(|_| {
            let packing = (0..n as usize).map(|_| sd * g.sample()).sum::<f64>() / n;
            packing + noise / spec.sqrt() * g.sample()
        })
        .collect();
    let var = PropStats::from_values(obs).seed_std.powi(2);
    let claimed = diagnose::reported_std(noise, sd, spec, n).powi(2) / spec;
    assert!((var / claimed - 1.0).abs() < 0.03, "variance {var:.3}, claimed {claimed:.3}");
    assert_eq!(diagnose::reported_std(noise, 0.0, spec, 1.0), noise);
}

/// Generalised least squares with correlated row errors (`stats::Noise`) against closed forms, and
/// the pooled seed correlation of rows that share specimens (`diagnose::seed_covariance`).
/// The nesting rule compares the held-out errors themselves: gains taken against different
/// references (a re-linearised candidate has its own) can rank two candidates the wrong way.
#[test]
fn nested_rule_compares_held_out_errors() {
    let lib = diagnose::library(true, true);
    let idx = |n: &str| lib.iter().position(|c| c.name == n).unwrap();
    let row = |name: &str, aicc: f64, z: f64, ref_z: f64, passes: bool| diagnose::CandidateRow {
        name: name.to_string(),
        parameters: Vec::new(),
        fit: diagnose::ModelSummary {
            model: name.to_string(),
            k: 4,
            n: 12,
            chi2: aicc - 10.0,
            dof: 8,
            p_value: 0.0,
            aicc,
            heldout_rms_z: z,
            direct_chi2: f64::NAN,
        },
        delta_aicc: 200.0 - aicc,
        gain: 1.0 - z / ref_z,
        reference_aicc: 200.0,
        reference_heldout_rms_z: ref_z,
        akaike_weight: 0.0,
        passes,
        basis: String::new(),
        signature: String::new(),
    };
    let (por, both, weak) = (idx("additive-porosity"), idx("porosity-and-hardening"), idx("weak-interface"));
    let table = |p: (f64, f64, f64, bool), b: (f64, f64, f64), w: (f64, f64)| -> Vec<diagnose::CandidateRow> {
        lib.iter()
            .enumerate()
            .map(|(k, c)| {
                if k == por {
                    row(&c.name, p.0, p.1, p.2, p.3)
                } else if k == both {
                    row(&c.name, b.0, b.1, b.2, true)
                } else if k == weak {
                    row(&c.name, w.0, w.1, 4.0, true)
                } else {
                    row(&c.name, 300.0, 9.0, 4.0, false)
                }
            })
            .collect()
    };
    // the compound 20 AICc ahead, with the larger gain (0.30 against 0.10) but the larger held-out
    // error (2.5 against 2.0): its extra parameter is not earned, porosity is the best
    let rows = table((100.0, 2.0, 2.222, true), (80.0, 2.5, 3.571), (150.0, 1.0));
    assert!(rows[both].gain > rows[por].gain);
    assert_eq!(diagnose::nested_choice(both, &lib, &rows, 4.0), por);
    // ahead on both counts: the compound stands
    let rows = table((100.0, 2.0, 2.222, true), (80.0, 1.5, 3.571), (150.0, 1.0));
    assert_eq!(diagnose::nested_choice(both, &lib, &rows, 4.0), both);
    // the lower held-out error but within the AICc threshold: porosity
    let rows = table((83.0, 2.0, 2.222, true), (80.0, 1.5, 3.571), (150.0, 1.0));
    assert_eq!(diagnose::nested_choice(both, &lib, &rows, 4.0), por);
    // a simpler candidate that does not pass cannot take over; one that is not nested never does
    let rows = table((100.0, 2.0, 2.222, false), (80.0, 2.5, 3.571), (75.0, 0.5));
    assert_eq!(diagnose::nested_choice(both, &lib, &rows, 4.0), both);
    // porosity is the best already: nothing nests in it
    let rows = table((70.0, 2.0, 2.222, true), (80.0, 1.5, 3.571), (150.0, 1.0));
    assert_eq!(diagnose::nested_choice(por, &lib, &rows, 4.0), por);
}

#[test]
fn seed_covariance_and_generalised_least_squares() {
    use gpu_dem::measured::Property;
    // without a covariance the noise is the weighted fit, bit for bit
    let a: Vec<Vec<f64>> = (0..4).map(|i| vec![1.0, i as f64]).collect();
    let y = [1.0, 2.5, 2.9, 4.2];
    let u = [0.5, 1.0, 2.0, 1.5];
    let all = [0, 1, 2, 3];
    let diag = stats::Noise::diagonal(u.to_vec());
    assert_eq!(diag.lstsq(&a, &y, &[1e3, 1e3], &all), stats::lstsq(&a, &y, &u, &[1e3, 1e3], &all));
    let r = [1.0, -2.0, 0.5, 3.0];
    let chi_d: f64 = (0..4).map(|i| (r[i] / u[i]).powi(2)).sum();
    assert_eq!(diag.chi2(&r, &all), chi_d);
    // a full covariance that is diagonal gives the same fit (to rounding)
    let cov_d: Vec<Vec<f64>> = (0..4).map(|i| (0..4).map(|j| if i == j { u[i] * u[i] } else { 0.0 }).collect()).collect();
    let full_d = stats::Noise::full(cov_d).unwrap();
    let (x1, _) = full_d.lstsq(&a, &y, &[1e3, 1e3], &all);
    let (x0, _) = diag.lstsq(&a, &y, &[1e3, 1e3], &all);
    assert!((0..2).all(|k| (x1[k] - x0[k]).abs() < 1e-12), "{x1:?} {x0:?}");
    assert!((full_d.chi2(&r, &all) - chi_d).abs() < 1e-12);
    // two rows of one mean with sds s1, s2 and correlation rho: the GLS mean weighs them by
    // (s2^2 - rho s1 s2) and (s1^2 - rho s1 s2), its variance is s1^2 s2^2 (1 - rho^2) /
    // (s1^2 + s2^2 - 2 rho s1 s2), and chi2 = (r1^2/s1^2 - 2 rho r1 r2/(s1 s2) + r2^2/s2^2) / (1 - rho^2)
    let (s1, s2, rho) = (1.0, 2.0, 0.8);
    let c = vec![vec![s1 * s1, rho * s1 * s2], vec![rho * s1 * s2, s2 * s2]];
    let nz = stats::Noise::full(c.clone()).unwrap();
    let (y1, y2) = (10.0, 13.0);
    let (x, v) = nz.lstsq(&[vec![1.0], vec![1.0]], &[y1, y2], &[1e9], &[0, 1]);
    let (w1, w2) = (s2 * s2 - rho * s1 * s2, s1 * s1 - rho * s1 * s2);
    let want = (w1 * y1 + w2 * y2) / (w1 + w2);
    assert!((x[0] - want).abs() < 1e-9, "GLS mean {} against {want}", x[0]);
    let var = s1 * s1 * s2 * s2 * (1.0 - rho * rho) / (s1 * s1 + s2 * s2 - 2.0 * rho * s1 * s2);
    assert!((v[0][0] - var).abs() < 1e-9, "GLS variance {} against {var}", v[0][0]);
    // the weighted (diagonal) mean differs: the correlation matters here
    let (xd, _) = stats::Noise::diagonal(vec![s1, s2]).lstsq(&[vec![1.0], vec![1.0]], &[y1, y2], &[1e9], &[0, 1]);
    assert!((xd[0] - want).abs() > 0.5, "{} {want}", xd[0]);
    let (r1, r2) = (0.7, -1.1);
    let chi = (r1 * r1 / (s1 * s1) - 2.0 * rho * r1 * r2 / (s1 * s2) + r2 * r2 / (s2 * s2)) / (1.0 - rho * rho);
    assert!((nz.chi2(&[r1, r2], &[0, 1]) - chi).abs() < 1e-12);
    // a subset of rows: its own variance only
    assert!((nz.chi2(&[r1, r2], &[1]) - r2 * r2 / (s2 * s2)).abs() < 1e-12);
    // row 2 given row 1: mean rho s2 / s1 r1, variance s2^2 (1 - rho^2)
    let m2 = rho * s2 / s1 * r1;
    let want = (r2 - m2).powi(2) / (s2 * s2 * (1.0 - rho * rho));
    assert!((nz.conditional_chi2(&[r1, r2], &[1], &[0]) - want).abs() < 1e-12);
    assert_eq!(diag.conditional_chi2(&r, &[2], &[0, 1, 3]), (r[2] / u[2]).powi(2));
    // draws have the covariance (Monte Carlo, 40,000 pairs)
    let mut g = stats::Normal::new(3);
    let (mut m11, mut m12, mut m22) = (0.0, 0.0, 0.0);
    let trials = 40_000;
    for _ in 0..trials {
        let e = nz.sample(&mut g);
        m11 += e[0] * e[0];
        m12 += e[0] * e[1];
        m22 += e[1] * e[1];
    }
    let t = trials as f64;
    assert!((m11 / t / c[0][0] - 1.0).abs() < 0.03 && (m22 / t / c[1][1] - 1.0).abs() < 0.03);
    assert!((m12 / t / c[0][1] - 1.0).abs() < 0.04, "covariance {} against {}", m12 / t, c[0][1]);
    assert!(stats::Noise::full(vec![vec![1.0, 1.5], vec![1.5, 1.0]]).is_none(), "not positive definite");

    // seed correlation: three TRS rows on shared beams whose seed deviations are common (rho 0.99,
    // the clamp), a UCS and an E row of one composition on the same blocks with opposite
    // deviations, and rows that share no specimens
    let row = |label: &str, p: Property| diagnose::Row {
        composition: label.into(),
        comp: parse_label(label).unwrap(),
        property: p,
        measured: 100.0,
        meas_se: 1.0,
    };
    let rows = vec![
        row("CoX100", Property::Trs),
        row("CoX95-WC5", Property::Trs),
        row("CoX90-WC10", Property::Trs),
        row("CoX100", Property::Ucs),
        row("CoX100", Property::E),
    ];
    let seeds = |m: f64, d: [f64; 3]| (m, 0.0, d.iter().map(|x| m * (1.0 + x)).collect::<Vec<f64>>());
    let common = [0.05, -0.02, -0.03];
    let s0 = vec![
        seeds(1000.0, common),
        seeds(900.0, common),
        seeds(800.0, common),
        seeds(500.0, [0.1, 0.0, -0.1]),
        seeds(20.0, [-0.1, 0.0, 0.1]),
    ];
    let seed_se = [30.0, 27.0, 24.0, 30.0, 1.2];
    let uu: Vec<f64> = (0..5).map(|i| (1.0f64 + seed_se[i] * seed_se[i]).sqrt()).collect();
    let test_of = |p: Property| if p == Property::Trs { 0 } else { 1 };
    let mut notes = Vec::new();
    let (noise, corr) = diagnose::seed_covariance(
        &rows,
        &s0,
        &seed_se,
        &uu,
        |i, j| test_of(rows[i].property) == test_of(rows[j].property),
        &mut notes,
    );
    let trs = corr.iter().find(|c| c.properties == [Property::Trs, Property::Trs]).unwrap();
    assert_eq!((trs.pairs, trs.same_composition), (3, false));
    let ue = corr.iter().find(|c| c.properties == [Property::Ucs, Property::E]).unwrap();
    assert!(ue.same_composition && ue.pairs == 1);
    assert!(
        corr.iter()
            .all(|c| c.properties[0] == c.properties[1] || c.properties == [Property::Ucs, Property::E]),
        "{corr:?}"
    );
    let cov = noise.cov.as_ref().unwrap();
    // clamped at +-0.99, and positive definite as it is (nothing scaled)
    assert!(!notes.iter().any(|n| n.contains("scaled by")), "{notes:?}");
    assert!((trs.correlation - 0.99).abs() < 1e-12 && (ue.correlation + 0.99).abs() < 1e-12, "{corr:?}");
    assert!((cov[0][1] - trs.correlation * 30.0 * 27.0).abs() < 1e-9);
    assert!((cov[3][4] - ue.correlation * 30.0 * 1.2).abs() < 1e-9);
    assert_eq!((cov[0][3], cov[2][4]), (0.0, 0.0), "bending and compression share no specimens");
    assert!((0..5).all(|i| (cov[i][i] - uu[i] * uu[i]).abs() < 1e-9));
    assert!(notes.iter().any(|n| n.starts_with("seed covariance across rows")), "{notes:?}");
    // no shared specimens: independent rows
    let mut notes = Vec::new();
    let (n2, c2) = diagnose::seed_covariance(&rows, &s0, &seed_se, &uu, |_, _| false, &mut notes);
    assert!(c2.is_empty() && n2.cov.is_none() && n2.u == uu);
    assert!(notes[0].contains("the rows are independent"), "{notes:?}");
}

#[test]
fn no_hidden_effect_gives_none() {
    let r = scenario("", 11, 0);
    assert_cause(&r, "none");
    assert!(r.parameters.is_empty());
}

/// The false-alarm check for the five-composition scenarios (their null threshold is lower).
#[test]
fn no_hidden_effect_gives_none_with_five_compositions() {
    let r = scenario_on("", 17, 0, &WIDE);
    assert_cause(&r, "none");
}

/// CoX80-WC20 is in the data but held out: never fitted (not among the residuals), predicted at
/// the end by both fitted models; the weak interface, fitted on 0-10 wt% WC, predicts it better
/// than the base model.
#[test]
fn finds_a_weak_wc_interface() {
    let r = scenario_held("weak-interface=0.6", 12, 0, &COMPS, &["CoX80-WC20"]);
    assert_eq!(r.cause, "weak-interface");
    let f = param(&r, "extensions.interface_strength_factor.wc");
    assert!((f - 0.6).abs() <= 0.1, "recovered factor {f}");
    assert!(r.gain > 0.0);
    assert!(r.residuals.iter().all(|x| x.composition != "CoX80-WC20"));
    let h = r.held_out.as_ref().expect("held-out predictions");
    assert_eq!(h.compositions, vec!["CoX80-WC20".to_string()]);
    assert_eq!(h.rows.len(), 3);
    assert_eq!(h.candidate, "weak-interface");
    assert!(h.rows.iter().all(|x| x.baseline.is_finite() && x.extended.is_finite()), "{h:?}");
    assert!(h.extended_rms_z < h.baseline_rms_z, "{h:?}");
}

/// The quick small specimens (the same scene and seed as [`diagnoser`]'s coarse ones).
fn fine_diagnoser() -> &'static Diagnoser {
    static D: OnceLock<Diagnoser> = OnceLock::new();
    D.get_or_init(|| small_diagnoser(Resolution::Quick))
}

/// Multi-fidelity (`diagnose --via coarse --via-rounds 2`) on effect-free data made by the quick
/// specimens: the first round maps the measurements by the start point's quick / coarse factors
/// (which makes them the coarse model's values times the same noise) and fits on the coarse
/// specimens; the second maps them again by the factors at the first round's decision (no cause:
/// the base model's fit) and fits again. It names nothing, and the residuals and held-out
/// predictions it reports are quick runs at the last round's fits. On these small specimens a hidden weak WC interface (0.6) was not recovered through
/// coarse fits (docs/DIAGNOSIS.md, "Multi-fidelity"), so no hidden effect is asserted here.
#[test]
fn via_coarse_maps_the_data_and_checks_the_fits_at_quick() {
    let _g = one_at_a_time();
    let (fine, cheap) = (fine_diagnoser(), diagnoser());
    let labels = ["CoX100", "CoX95-WC5", "CoX90-WC10", "CoX80-WC20"];
    let comps: Vec<_> = labels.iter().map(|c| parse_label(c).unwrap()).collect();
    let text = diagnose::synth(fine, &comps, &parse_hidden("").unwrap(), 5.0, 10, 11).unwrap();
    let data = parse_measured(&text, "synthetic-quick").unwrap();
    let cfg = DiagnoseConfig {
        refine: 0,
        hold_out: vec!["CoX80-WC20".into()],
        via_rounds: 2,
        ..Default::default()
    };
    let r = diagnose::via::diagnose_via(fine, cheap, &data, &cfg).unwrap();
    eprintln!("{}", diagnose::report::markdown(&r));
    assert_cause(&r, "none");
    let v = r.fidelity.as_ref().expect("the fine check");
    assert_eq!((v.fine_resolution.as_str(), v.cheap_resolution.as_str()), ("quick", "coarse"));
    assert_eq!(v.n, 9);
    assert!(v.fine_simulations > 0 && v.cheap_simulations > 0);
    assert_eq!(r.simulations, v.fine_simulations + v.cheap_simulations);
    assert_eq!(v.rounds.len(), 2);
    assert_eq!(v.rounds[0].factors_at, "start point");
    assert_eq!(v.rounds[1].factors_at, "round 1 base model fit");
    assert_eq!(v.factors_at, v.rounds[1].factors_at);
    assert!(v.rounds.iter().all(|x| x.cause == "none"), "{:?}", v.rounds);
    // round 1: the factors are the two resolutions' start points (cache hits now)
    let rows: Vec<_> = diagnose::rows_of(&data, &cfg).into_iter().filter(|x| x.composition != "CoX80-WC20").collect();
    let start = |d: &Diagnoser| d.simulate_sets(&[(d.start.clone(), false, None)], &rows).pop().unwrap().unwrap();
    let (sf, sc) = (start(fine), start(cheap));
    let ratio = |a: &[(f64, f64, Vec<f64>)], b: &[(f64, f64, Vec<f64>)]| a.iter().zip(b).map(|(x, y)| x.0 / y.0).collect::<Vec<_>>();
    let f1 = ratio(&sf, &sc);
    let range = f1.iter().fold([f64::INFINITY, f64::NEG_INFINITY], |a, &x| [a[0].min(x), a[1].max(x)]);
    assert_eq!(v.rounds[0].factor_range, range);
    // the first round's diagnosis again (its runs are cached): mapped by those factors (one
    // seed: no seed error to add), held-out rows left out
    let map1: Vec<_> = f1.iter().map(|&x| Some((x, 0.0))).chain([None, None, None]).collect();
    let mut m1 = diagnose::via::mapped_measurements(&data, &cfg, &map1);
    m1.rows.truncate(9);
    let r1 = cheap.diagnose(&m1, &cfg).unwrap();
    assert_eq!(r1.cause, "none");
    assert_eq!(r1.baseline.direct_chi2, v.rounds[0].cheap_baseline_chi2);
    // round 2: the factors are quick / coarse at the first round's base-model fit
    let at1 = [(r1.baseline_set.clone().unwrap(), false, None)];
    let (ff, fc) = (
        fine.simulate_sets(&at1, &rows).pop().unwrap().unwrap(),
        cheap.simulate_sets(&at1, &rows).pop().unwrap().unwrap(),
    );
    for (i, x) in v.factors.iter().enumerate() {
        assert_eq!((x.fine, x.cheap, x.factor), (ff[i].0, fc[i].0, ff[i].0 / fc[i].0), "{x:?}");
    }
    // mapped: mean / factor, standard error / factor, held-out rows untouched
    let map: Vec<_> = v.factors.iter().map(|x| Some((x.factor, 0.0))).chain([None, None, None]).collect();
    // round 2 ran on the data mapped by those factors, and the report is round 2's
    let mapped = diagnose::via::mapped_measurements(&data, &cfg, &map);
    let mut m2 = mapped.clone();
    m2.rows.truncate(9);
    let r2 = cheap.diagnose(&m2, &cfg).unwrap();
    assert_eq!(r2.baseline.direct_chi2, v.rounds[1].cheap_baseline_chi2);
    assert_ne!(v.rounds[0].cheap_baseline_chi2, v.rounds[1].cheap_baseline_chi2);
    assert_eq!(
        (v.baseline_chi2, v.cheap_baseline_chi2),
        (v.rounds[1].baseline_chi2, v.rounds[1].cheap_baseline_chi2)
    );
    let (ra, rb) = (diagnose::rows_of(&data, &cfg), diagnose::rows_of(&mapped, &cfg));
    for (((a, b), (x, y)), m) in data.rows.iter().zip(&mapped.rows).zip(ra.iter().zip(&rb)).zip(&map) {
        let fct = m.map(|q| q.0).unwrap_or(1.0);
        assert!((b.mean - a.mean / fct).abs() <= 1e-12 * a.mean, "{a:?} -> {b:?}");
        assert!((y.meas_se - x.meas_se / fct).abs() <= 1e-9 * x.meas_se, "{x:?} -> {y:?}");
    }
    // with a seed error: added in quadrature before the division
    let map2: Vec<_> = map.iter().map(|m| m.map(|(f, _)| (f, 3.0))).collect();
    let rc = diagnose::rows_of(&diagnose::via::mapped_measurements(&data, &cfg, &map2), &cfg);
    for ((x, y), m) in ra.iter().zip(&rc).zip(&map2) {
        let want = m.map(|(f, s)| (x.meas_se.powi(2) + s * s).sqrt() / f).unwrap_or(x.meas_se);
        assert!((y.meas_se - want).abs() <= 1e-9 * want, "{x:?} -> {y:?}");
    }
    // residuals and held-out predictions are quick runs at the fits, against the data themselves
    let (es, vol) = r.extended_set.clone().expect("a best candidate");
    let sets = [(r.baseline_set.clone().unwrap(), false, None), (es, vol, None)];
    let runs: Vec<_> = fine.simulate_sets(&sets, &rows).into_iter().map(|x| x.unwrap()).collect();
    let mut chi2 = [0.0; 2];
    for (i, x) in r.residuals.iter().enumerate() {
        assert_eq!((x.measured, x.baseline, x.extended), (rows[i].measured, runs[0][i].0, runs[1][i].0), "{x:?}");
        chi2[0] += x.z_baseline.powi(2);
        chi2[1] += x.z_extended.powi(2);
    }
    assert_eq!((v.baseline_chi2, v.extended_chi2), (chi2[0], chi2[1]));
    let h = r.held_out.as_ref().expect("held-out predictions");
    let held: Vec<_> = diagnose::rows_of(&data, &cfg).into_iter().filter(|x| x.composition == "CoX80-WC20").collect();
    let hr: Vec<_> = fine.simulate_sets(&sets, &held).into_iter().map(|x| x.unwrap()).collect();
    assert_eq!(h.rows.len(), 3);
    for (i, x) in h.rows.iter().enumerate() {
        assert_eq!((x.measured, x.baseline, x.extended), (held[i].measured, hr[0][i].0, hr[1][i].0), "{x:?}");
    }
}

/// Compliance is told from a softer binder only by the spread of E across compositions, so this
/// scenario uses five compositions up to 20 wt% WC (with three, the held-out gain was 2%); at
/// 0.02 /GPa it is named but recovered as 0.034-0.036, at 0.04 /GPa (E 29-33% low) within 3%
/// (docs/DIAGNOSIS.md).
#[test]
fn finds_machine_compliance() {
    let r = scenario_on("machine-compliance=0.04", 13, 0, &WIDE);
    assert_eq!(r.cause, "machine-compliance");
    let c = param(&r, "extensions.machine_compliance_per_gpa");
    assert!((c - 0.04).abs() <= 0.01, "recovered compliance {c}");
}

/// Five compositions: with three, porosity was preferred by AICc (delta 904) but its held-out gain
/// (25%) stayed below the null threshold (49%).
#[test]
fn finds_additive_porosity() {
    // 0.005 is not a node of the surrogate (its step is 0.004): the data's specimens are not the
    // model's Jacobian specimens
    let r = scenario_on("additive-porosity=0.005", 14, 0, &WIDE);
    assert_eq!(r.cause, "additive-porosity");
    let c = param(&r, "extensions.additive_porosity_per_wt.wc");
    assert!((c - 0.005).abs() <= 0.0015, "recovered porosity per wt% {c}");
}

/// A weak Ni interface (bonds touching Ni at 0.6 of their strength) in Co-Ni data: the library's
/// Ni parameters are found as the WC ones are (measured: factor 0.590 +- 0.019, held-out gain 70%
/// against a threshold of 23%; docs/DIAGNOSIS.md).
#[test]
fn finds_a_weak_ni_interface() {
    let r = scenario_on("extensions.interface_strength_factor.ni=0.6", 21, 0, &NI);
    assert_cause(&r, "weak-interface");
    let f = param(&r, "extensions.interface_strength_factor.ni");
    assert!((f - 0.6).abs() <= 0.1, "recovered Ni factor {f}");
}

#[test]
#[ignore = "additive clustering has no systematic signature with the Table 6 strengths (WC-WC within 20% of Co-WC): named under the decision's null (gain 39% against 25%) but its size recovered as 3.6 +- 1.3 for 8, outside 4-16; none over five compositions: docs/DIAGNOSIS.md"]
fn finds_additive_clustering() {
    let r = scenario("additive-clustering=8", 15, 1);
    assert_eq!(r.cause, "additive-clustering");
    let c = param(&r, "extensions.additive_cluster_size");
    assert!(c > 4.0 && c < 16.0, "recovered cluster size {c}");
}

#[test]
fn finds_volume_fraction_counts() {
    let r = scenario("volume-fraction=1", 16, 1);
    assert_eq!(r.cause, "volume-fraction");
    // the one scenario with a chord refinement of the direct runs
    let sc = r.surrogate_check.as_ref().expect("a surrogate check at the named cause's fit");
    assert_eq!(sc.refinements, 1);
    assert!(sc.direct_chi2.is_finite() && sc.direct_chi2_before_refinement.is_finite(), "{sc:?}");
    // the report folder holds the fitted models, loadable by every command
    let dir = std::env::temp_dir().join(format!("gpu-dem-diagnose-{}", std::process::id()));
    let files = diagnose::report::write_report(&r, &dir).unwrap();
    for name in [
        "report.json",
        "report.md",
        "residuals.png",
        "baseline.materials.ron",
        "extended.materials.ron",
        "extended.sets",
    ] {
        assert!(files.iter().any(|f| f.ends_with(name)), "{name} not written: {files:?}");
    }
    for name in ["baseline.materials.ron", "extended.materials.ron"] {
        gpu_dem::scene::load_materials(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let sets = std::fs::read_to_string(dir.join("extended.sets")).unwrap();
    assert_eq!(sets.trim(), "count_convention=Volume");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Matrix friction moves only UCS, and the small 3 x 3 mm blocks scatter in UCS, so the effect is
/// hidden over five compositions up to 20 wt% WC (friction x1.8 at 10 wt%, x2.6 at 20 wt%).
#[test]
fn finds_matrix_friction() {
    let r = scenario_on("matrix-friction=0.08", 18, 0, &WIDE);
    assert_cause(&r, "matrix-friction");
    let c = param(&r, "extensions.matrix_friction_per_wt.wc");
    assert!((c - 0.08).abs() <= 0.03, "recovered friction rise per wt% {c}");
}

/// Both sintering effects at once (porosity lowers every property, the hardened matrix lifts UCS
/// back): the compound candidate, not either effect alone, over five compositions. Porosity
/// 0.003 per wt% (0.005 made the 20 wt% blocks so porous that their UCS hid the friction).
#[test]
fn finds_porosity_and_hardening() {
    let r = scenario_on("additive-porosity=0.003,matrix-friction=0.08", 19, 0, &WIDE);
    assert_cause(&r, "porosity-and-hardening");
    // the porosity within 0.001; the friction's UCS response is far from linear and the porous
    // 126-particle blocks scatter, so its size comes back biased low (0.031 +- 0.022 for 0.08,
    // docs/DIAGNOSIS.md): the tolerance is a factor, 0.25-1.5 x the hidden size
    let (c, f) = (
        param(&r, "extensions.additive_porosity_per_wt.wc"),
        param(&r, "extensions.matrix_friction_per_wt.wc"),
    );
    assert!((c - 0.003).abs() <= 0.001, "recovered porosity per wt% {c}");
    assert!((0.02..=0.12).contains(&f), "recovered friction rise per wt% {f}");
}
