//! Identifiability study of the diagnosis (docs/DIAGNOSIS.md): effects x sizes x noise seeds on
//! synthetic data, the confusion matrix of named causes, the recovered sizes and the false-alarm
//! rate on effect-free data.
//!
//! ```text
//! cargo run --release --example identifiability -- [crn|independent|lab|lab-own|lab-cov] [replicates] [out.md] [compositions] [effects] [wc|ni] [draw]
//! ```
//!
//! `effects`: comma-separated effect names to run (`none` included), default all. The last
//! argument names the additive whose parameter the weak interface, the porosity and the matrix
//! friction hide (default `wc`; with `ni` they hide `extensions.*.ni` by its scene path, and the
//! study runs only the effects with a Ni parameter). `draw` (default 1) picks another independent
//! draw of every random input: draw d shifts the model's seeds by 3 (d - 1), the data's specimen
//! seeds by 100 (d - 1) and the noise seeds by 100 (d - 1), so draws 1, 2, ... of a regime are
//! independent repetitions of the whole study (draw 1 is the documented one).
//!
//! * `crn`: the synthetic data are simulated on the same specimens (seed 1) as the diagnosis
//!   (common random numbers: packing noise cancels, only measurement noise is left);
//! * `independent`: the data come from other specimens (seeds 101, 102, 103) than the diagnosis
//!   (seeds 1, 2, 3), as real measurements would: packing noise enters the residuals and the
//!   diagnosis learns its size from its own seed spread. One seed's packing is shared by every
//!   composition (only the particle kinds differ), so the data's packing error is common to the
//!   compositions;
//! * `lab`: each composition's data from its own specimens (seeds 101 + 10 k, 102 + 10 k,
//!   103 + 10 k for the k-th), independent across compositions as a laboratory's specimens are.
//!   The model's seeds 1, 2, 3 serve every composition (its packing error is common to them);
//! * `lab-own`: the data of `lab`, and the model's specimens per composition too
//!   (`EvalSettings::per_composition_seeds`; `--seed-scheme per-composition`), so that the
//!   model's packing errors are as independent across rows as the diagnosis's statistics assume;
//! * `lab-cov`: the data and model specimens of `lab` (shared model seeds), diagnosed with the seed
//!   covariance across rows (`--seed-covariance`): the statistics allow for the model's packings
//!   being common to the compositions instead of assuming independent rows.
//!
//! Specimens: 12 x 3 mm beams (span 10 mm), 3 x 3 mm blocks, coarse, 0.4 m/s, noise 5% of the
//! mean with 10 specimens per row. Compositions (comma-separated labels): by default the five of
//! the CI's porosity and compliance scenarios, CoX100, CoX97-WC3, CoX95-WC5, CoX90-WC10,
//! CoX80-WC20.

use gpu_dem::calibrate::eval::{small_specimen_sets, EvalSettings};
use gpu_dem::diagnose::{self, parse_hidden, parse_label, DiagnoseConfig, Diagnoser};
use gpu_dem::measured::parse_measured;
use gpu_dem::scene::{load_scene, Resolution};
use std::fmt::Write;

fn diagnoser(seeds: Vec<u64>, per_composition: bool) -> Diagnoser {
    let ls = load_scene("coX100.ron", &small_specimen_sets(), None).expect("scene");
    let m = ls.materials.clone();
    let mut settings = EvalSettings::new(Resolution::Coarse, seeds, std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2));
    settings.per_composition_seeds = per_composition;
    Diagnoser::new(ls, m, settings).expect("diagnoser")
}

/// (effect name, hidden sizes, scene path of the recovered size or "" for the switch) with the
/// per-additive parameters of `additive` (`wc` or `ni`); for `ni` only the effects that have a Ni
/// parameter.
fn effects(additive: &str) -> Vec<(&'static str, Vec<f64>, String)> {
    let per = |field: &str| format!("extensions.{field}.{additive}");
    let all = vec![
        ("none", vec![0.0], String::new()),
        ("weak-interface", vec![0.9, 0.8, 0.6], per("interface_strength_factor")),
        ("additive-porosity", vec![0.002, 0.005, 0.01], per("additive_porosity_per_wt")),
        (
            "machine-compliance",
            vec![0.01, 0.02, 0.04],
            "extensions.machine_compliance_per_gpa".to_string(),
        ),
        ("additive-clustering", vec![4.0, 8.0, 20.0], "extensions.additive_cluster_size".to_string()),
        ("volume-fraction", vec![1.0], String::new()),
        ("matrix-friction", vec![0.02, 0.04, 0.08], per("matrix_friction_per_wt")),
    ];
    match additive {
        "wc" => all,
        "ni" => all.into_iter().filter(|e| e.0 == "none" || e.2.ends_with(".ni")).collect(),
        a => panic!("additive `{a}`: expected wc or ni"),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let regime = args.first().cloned().unwrap_or_else(|| "crn".into());
    let reps: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let out = args.get(2).cloned().unwrap_or_else(|| format!("identifiability-{regime}.md"));
    let draw: u64 = match args.get(6) {
        None => 1,
        Some(s) => s
            .parse()
            .ok()
            .filter(|&d| d >= 1)
            .unwrap_or_else(|| panic!("draw `{s}`: expected a whole number from 1")),
    };
    let (model_seeds, data_seeds) = match regime.as_str() {
        "crn" => (vec![1], None),
        "independent" | "lab" | "lab-own" | "lab-cov" => (vec![1, 2, 3], Some(vec![101, 102, 103])),
        r => panic!("regime `{r}`: expected crn, independent, lab, lab-own or lab-cov"),
    };
    let model_seeds: Vec<u64> = model_seeds.iter().map(|s| s + 3 * (draw - 1)).collect();
    let data_seeds: Option<Vec<u64>> = data_seeds.map(|v| v.iter().map(|s| s + 100 * (draw - 1)).collect());
    let lab_data = regime.starts_with("lab");
    let t0 = std::time::Instant::now();
    let d = diagnoser(model_seeds.clone(), regime == "lab-own");
    let dd = data_seeds.clone().map(|s| diagnoser(s, false));
    let labels = args
        .get(3)
        .cloned()
        .unwrap_or_else(|| "CoX100,CoX97-WC3,CoX95-WC5,CoX90-WC10,CoX80-WC20".into());
    let comps: Vec<_> = labels
        .split(',')
        .map(|c| parse_label(c.trim()).unwrap_or_else(|e| panic!("composition `{c}`: {e}")))
        .collect();
    // `lab`: every composition's data from its own specimens (the data seeds + 10 k for the k-th
    // composition), as a laboratory's are
    let lab: Vec<Diagnoser> = match (&data_seeds, lab_data) {
        (Some(s), true) => (0..comps.len() as u64)
            .map(|k| diagnoser(s.iter().map(|x| x + 10 * k).collect(), false))
            .collect(),
        _ => Vec::new(),
    };
    let cfg = DiagnoseConfig {
        direct: true,
        refine: 1,
        seed_covariance: regime == "lab-cov",
        ..Default::default()
    };
    let names: Vec<&str> = std::iter::once("none").chain(diagnose::CANDIDATES).collect();
    // rows: (effect, size, rep, named, recovered, delta aicc, gain)
    let mut rows: Vec<(String, f64, u64, String, f64, f64, f64)> = Vec::new();
    let only: Option<Vec<String>> = args.get(4).map(|s| s.split(',').map(|e| e.trim().to_string()).collect());
    let chosen = |e: &str| only.as_ref().is_none_or(|o| o.iter().any(|x| x == e));
    let additive = args.get(5).cloned().unwrap_or_else(|| "wc".into());
    let effects: Vec<_> = effects(&additive).into_iter().filter(|e| chosen(e.0)).collect();
    for (eff, sizes, path) in &effects {
        let eff = *eff;
        let reps_here = if eff == "none" { reps * 3 } else { reps };
        for &size in sizes {
            for rep in 0..reps_here {
                // by the scene path of the table (the volume switch, which has none, by its name)
                let hide = match eff {
                    "none" => String::new(),
                    _ if path.is_empty() => format!("{eff}={size}"),
                    _ => format!("{path}={size}"),
                };
                let hidden = parse_hidden(&hide).unwrap();
                let noise_seed = 1000 + 100 * (draw - 1) + rep;
                let text = if lab.is_empty() {
                    diagnose::synth(dd.as_ref().unwrap_or(&d), &comps, &hidden, 5.0, 10, noise_seed).expect("synth")
                } else {
                    // one file: the header once, then each composition's rows from its own specimens
                    let mut t = String::new();
                    for (k, (c, dk)) in comps.iter().zip(&lab).enumerate() {
                        let part = diagnose::synth(dk, std::slice::from_ref(c), &hidden, 5.0, 10, noise_seed + 7919 * k as u64).expect("synth");
                        let skip = if k == 0 { 0 } else { part.find('\n').map(|i| i + 1).unwrap_or(0) };
                        t.push_str(&part[skip..]);
                    }
                    t
                };
                let data = parse_measured(&text, &format!("synthetic[{hide}]")).unwrap();
                let r = d.diagnose(&data, &cfg).expect("diagnose");
                // the hidden effect's own candidate: the recovered size and every fitted parameter
                // (with WC and Ni in the data, both)
                let own = r.candidates.iter().find(|c| c.name == eff);
                let rec = own
                    .and_then(|c| c.parameters.iter().find(|p| !path.is_empty() && p.name == *path))
                    .map(|p| p.value)
                    .unwrap_or(f64::NAN);
                let best = r.candidates.iter().find(|c| c.name == r.best_candidate);
                let fitted: Vec<String> = own
                    .map(|c| c.parameters.iter().map(|p| format!("{} {:.4}", p.name, p.value)).collect())
                    .unwrap_or_default();
                eprintln!(
                    "[{:6.0} s] {eff}={size} rep {rep}: named {} (best {} dAICc {:.1} gain {:.0}%), recovered {rec:.4} [{}]",
                    t0.elapsed().as_secs_f64(),
                    r.cause,
                    r.best_candidate,
                    best.map(|c| c.delta_aicc).unwrap_or(f64::NAN),
                    100.0 * r.best_gain,
                    fitted.join(", ")
                );
                for note in r.notes.iter().filter(|n| n.starts_with("seed covariance")) {
                    eprintln!("           {note}");
                }
                eprintln!(
                    "           candidates (delta AICc, gain): {}",
                    r.candidates
                        .iter()
                        .map(|c| format!("{} {:.1} {:.0}%", c.name, c.delta_aicc, 100.0 * c.gain))
                        .collect::<Vec<_>>()
                        .join("; ")
                );
                rows.push((
                    eff.to_string(),
                    size,
                    rep,
                    r.cause.clone(),
                    rec,
                    best.map(|c| c.delta_aicc).unwrap_or(f64::NAN),
                    r.best_gain,
                ));
            }
        }
    }
    // report
    let mut md = String::new();
    let _ = writeln!(md, "# Identifiability study: regime `{regime}`\n");
    let _ = writeln!(
        md,
        "Model specimen seeds {model_seeds:?}{}; data specimen seeds {}; {reps} noise replicates per effect size ({} without effect); 12 x 3 mm beams, 3 x 3 mm blocks, coarse, 0.4 m/s; {labels}; hidden additive parameters: {additive}; noise 5% of the mean, 10 specimens per row. Made by `cargo run --release --example identifiability -- {regime} {reps} {out} {labels}{}{}{}` in {:.0} s on {} threads; {} simulations.\n",
        if d.ev.settings.per_composition_seeds {
            " per composition (`composition_seed`: each composition its own specimens)"
        } else {
            ""
        },
        match (&data_seeds, lab.is_empty()) {
            (Some(s), true) => format!("{s:?}"),
            (Some(s), false) => format!(
                "{} + 10 k, {} + 10 k, {} + 10 k for the k-th composition (each composition its own specimens)",
                s[0], s[1], s[2]
            ),
            (None, _) => "the same (common random numbers)".into(),
        },
        reps * 3,
        args.get(4).map(|e| format!(" {e}")).unwrap_or_default(),
        args.get(5).map(|e| format!(" {e}")).unwrap_or_default(),
        args.get(6).map(|e| format!(" {e}")).unwrap_or_default(),
        t0.elapsed().as_secs_f64(),
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2),
        d.simulations() + dd.as_ref().map(|x| x.simulations()).unwrap_or(0) + lab.iter().map(|x| x.simulations()).sum::<usize>()
    );
    let _ = writeln!(md, "## Confusion matrix (rows: hidden effect and size; columns: named cause, counts)\n");
    let _ = writeln!(md, "| hidden | size | {} | recovered size (mean, min-max) |", names.join(" | "));
    let _ = writeln!(md, "|---|---|{}---|", "---|".repeat(names.len()));
    for (eff, sizes, _) in &effects {
        let eff = *eff;
        for &size in sizes {
            let sel: Vec<_> = rows.iter().filter(|r| r.0 == eff && r.1 == size).collect();
            let counts: Vec<String> = names.iter().map(|n| sel.iter().filter(|r| r.3 == *n).count().to_string()).collect();
            let rec: Vec<f64> = sel.iter().filter(|r| r.3 == eff).map(|r| r.4).filter(|v| v.is_finite()).collect();
            let rs = if rec.is_empty() {
                "-".to_string()
            } else {
                let mean = rec.iter().sum::<f64>() / rec.len() as f64;
                let lo = rec.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = rec.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                format!("{mean:.4} ({lo:.4}-{hi:.4})")
            };
            let sz = if eff == "none" || eff == "volume-fraction" {
                "-".to_string()
            } else {
                format!("{size}")
            };
            let _ = writeln!(md, "| {eff} | {sz} | {} | {rs} |", counts.join(" | "));
        }
    }
    let nulls: Vec<_> = rows.iter().filter(|r| r.0 == "none").collect();
    let fa = nulls.iter().filter(|r| r.3 != "none").count();
    let _ = writeln!(md, "\nFalse alarms on effect-free data: {fa} of {}.\n", nulls.len());
    let _ = writeln!(md, "## Smallest size found reliably\n");
    let _ = writeln!(
        md,
        "The weakest size such that it and every stronger size tried were named correctly in every replicate.\n"
    );
    for (eff, sizes, _) in effects.iter().filter(|e| e.0 != "none") {
        let eff = *eff;
        let all_found = |s: f64| {
            let sel: Vec<_> = rows.iter().filter(|r| r.0 == eff && r.1 == s).collect();
            !sel.is_empty() && sel.iter().all(|r| r.3 == eff)
        };
        // strongest first: the smallest factor for weak-interface, the largest size otherwise
        let mut order = sizes.clone();
        order.sort_by(|a, b| {
            if eff == "weak-interface" {
                a.partial_cmp(b).unwrap()
            } else {
                b.partial_cmp(a).unwrap()
            }
        });
        let reliable = order.iter().copied().take_while(|&s| all_found(s)).last();
        let txt = match (eff, reliable) {
            ("volume-fraction", Some(_)) => "found (switch)".to_string(),
            (_, Some(v)) => format!("{v}"),
            (_, None) => "not found reliably at the sizes tried".to_string(),
        };
        let _ = writeln!(md, "- {eff}: {txt}");
    }
    let _ = writeln!(
        md,
        "\n## Every run\n\n| hidden | size | replicate | named | best delta AICc | best gain | recovered |\n|---|---|---|---|---|---|---|"
    );
    for r in &rows {
        let _ = writeln!(md, "| {} | {} | {} | {} | {:.1} | {:.0}% | {:.4} |", r.0, r.1, r.2, r.3, r.5, 100.0 * r.6, r.4);
    }
    gpu_dem::report::write_atomic(std::path::Path::new(&out), md.as_bytes()).expect("write report");
    eprintln!("wrote {out}");
}
