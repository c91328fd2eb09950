//! Bad input gives a clear error naming the file, line and field, and nothing is written.

use gpu_dem::scene::{apply_overrides, find_field_line, load_scene, parse_scene};
use std::path::PathBuf;

/// Writes a scene `name` beside its own copy of the material table, in a folder of its own: the
/// tests run in parallel, and a copy into a shared folder could be read half-written.
fn tmp_scene(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gpu-dem-scene-errors-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron"), dir.join("materials.ron")).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn err_of(name: &str, text: &str) -> gpu_dem::scene::SceneError {
    let p = tmp_scene(name, text);
    load_scene(p.to_str().unwrap(), &[], None).unwrap_err()
}

#[test]
fn unknown_key_names_line() {
    let e = err_of(
        "unknown.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (mean_radius_m: 24e-6, radious_ratio: 1.1),\n)\n",
    );
    let s = e.to_string();
    assert!(s.contains("unknown.ron:4"), "{s}");
    assert!(s.contains("radious_ratio"), "{s}");
}

#[test]
fn an_unclosed_bracket_is_named_as_the_likely_cause() {
    // RON meets the missing `)` only where the text runs out: the message says what to look for
    let e = parse_scene(
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0, ni_wt: 0.0),\n    specimen: (porosity: 0.1\n)\n",
        "open.ron",
    )
    .unwrap_err();
    let s = e.to_string();
    assert!(s.starts_with("open.ron:5:") && s.contains("a closing bracket is missing"), "{s}");
    assert_eq!(e.field, None, "the last key read is not the one at fault: {s}");
    let e = parse_scene("(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0, ni_wt: 0.0)\n", "eof.ron").unwrap_err();
    let s = e.to_string();
    assert!(
        s.starts_with("eof.ron:3:") && s.contains("a closing bracket is missing") && !s.contains("ni_wt"),
        "{s}"
    );
    // a comma missing between two values keeps its line and the key before it
    let e = parse_scene(
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0 wc_wt: 0.0, ni_wt: 0.0),\n)\n",
        "comma.ron",
    )
    .unwrap_err();
    let s = e.to_string();
    assert!(s.starts_with("comma.ron:3:") && s.contains("Expected comma (a `,` missing"), "{s}");
}

#[test]
fn negative_radius_names_file_line_and_field() {
    let e = err_of(
        "neg.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (\n        mean_radius_m: -24e-6,\n    ),\n)\n",
    );
    assert_eq!(e.line, Some(5), "{e}");
    assert_eq!(e.field.as_deref(), Some("specimen.mean_radius_m"));
    assert!(e.to_string().contains("neg.ron:5: field `specimen.mean_radius_m`"), "{e}");
}

#[test]
fn porosity_ratio_and_composition_ranges() {
    let e = err_of(
        "por.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (porosity: 1.2),\n)\n",
    );
    assert_eq!(e.field.as_deref(), Some("specimen.porosity"));
    assert_eq!(e.line, Some(4));
    let e = err_of(
        "ratio.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (radius_ratio: 0.9),\n)\n",
    );
    assert_eq!(e.field.as_deref(), Some("specimen.radius_ratio"));
    assert!(e.message.contains(">= 1"), "{e}");
    let e = err_of("comp.ron", "(\n    name: \"x\",\n    composition: (cox_wt: 90.0, wc_wt: 5.0),\n)\n");
    assert_eq!(e.field.as_deref(), Some("composition.cox_wt"));
    assert!(e.message.contains("sums to 95"), "{e}");
    assert_eq!(e.line, Some(3));
}

#[test]
fn missing_pair_in_material_table() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-pair-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")).unwrap();
    // drop the two lines of the Ni-WC entry
    let lines: Vec<&str> = m.lines().collect();
    let k = lines.iter().position(|l| l.contains("\"Ni-WC\"")).unwrap();
    let m2: String = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != k && *i != k + 1)
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    std::fs::write(dir.join("materials.ron"), &m2).unwrap();
    std::fs::write(dir.join("s.ron"), "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0))").unwrap();
    let e = load_scene(dir.join("s.ron").to_str().unwrap(), &[], None).unwrap_err();
    let s = e.to_string();
    assert!(s.contains("materials.ron"), "{s}");
    assert!(s.contains("field `pairs.Ni-WC`: missing pair Ni-WC"), "{s}");
}

#[test]
fn reversed_pair_name_is_the_same_pair() {
    let m = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")).unwrap();
    let mats: gpu_dem::material::Materials = ron::from_str(&m.replace("\"Co-WC\"", "\"WC-Co\"")).unwrap();
    let t = mats.table().unwrap();
    let t0: gpu_dem::material::Materials = ron::from_str(&m).unwrap();
    assert_eq!(t, t0.table().unwrap());
}

/// A bad value in a pair spelt in reverse ("WC-Co") is reported on its own line, under the
/// spelling the file uses.
#[test]
fn a_reversed_pairs_bad_value_names_its_line() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-rev-pair-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")).unwrap();
    let line = m.lines().position(|l| l.contains("\"Co-WC\"")).unwrap() + 1;
    let bad = m.replace(
        "\"Co-WC\": (contact_bond_normal_strength_pa: 1.0e8",
        "\"WC-Co\": (contact_bond_normal_strength_pa: -1.0e8",
    );
    assert_ne!(bad, m);
    std::fs::write(dir.join("materials.ron"), &bad).unwrap();
    std::fs::write(dir.join("s.ron"), "(name: \"x\", composition: (cox_wt: 90.0, wc_wt: 10.0))").unwrap();
    let s = load_scene(dir.join("s.ron").to_str().unwrap(), &[], None).unwrap_err().to_string();
    assert!(
        s.contains(&format!(
            "materials.ron:{line}: field `pairs.WC-Co.contact_bond_normal_strength_pa`: must be finite and >= 0"
        )),
        "{s}"
    );
}

#[test]
fn set_overrides_and_their_errors() {
    let s = parse_scene("(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0))", "inline").unwrap();
    // a byte-order mark before the scene is no part of it
    assert_eq!(
        parse_scene("\u{feff}(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0))", "bom.ron").unwrap(),
        s
    );
    // an error after an invisible mark that RON reads as white space (several bytes long) names
    // its field instead of panicking
    let e = parse_scene("(name: \"x\",\n bending: (speed_m_s: 0.1,\u{200e}sample_every: fast),\n)", "mark.ron").unwrap_err();
    assert_eq!((e.line, e.field.as_deref()), (Some(2), Some("bending.sample_every")), "{e}");
    let s2 = apply_overrides(&s, &["bending.speed_m_s=0.05".into(), "specimen.packing=Hexagonal".into(), "seed=9".into()]).unwrap();
    assert_eq!(s2.bending.speed_m_s, 0.05);
    assert_eq!(s2.seed, 9);
    assert_eq!(s2.specimen.packing, gpu_dem::scene::Packing::Hexagonal);
    let e = apply_overrides(&s, &["bending.sped=1".into()]).unwrap_err();
    assert!(e.to_string().contains("unknown field `sped`"), "{e}");
    assert!(e.to_string().contains("--set bending.sped=1"), "{e}");
    // a value of the wrong type names its own `--set` and field, among several
    let e = apply_overrides(&s, &["seed=3".into(), "bending.speed_m_s=fast".into(), "solver.damping=0.5".into()]).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("bending.speed_m_s"), "{e}");
    assert!(e.to_string().starts_with("--set bending.speed_m_s=fast: field `bending.speed_m_s`"), "{e}");
    assert!(e.to_string().contains("`fast`"), "{e}");
    let e = apply_overrides(&s, &["nonsense".into()]).unwrap_err();
    assert!(e.to_string().contains("path=value"), "{e}");
    // a --set value out of range is caught by validation
    let p = tmp_scene("ok.ron", "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0))");
    let e = load_scene(p.to_str().unwrap(), &["solver.damping=1.5".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("solver.damping"));
    let e = load_scene(p.to_str().unwrap(), &["solver.max_added_mass=-0.1".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("solver.max_added_mass"));
    assert!(e.to_string().contains("fraction >= 0"), "{e}");
    // the extensions' ranges: a negative rolling coefficient, a friction factor that is not positive
    let e = load_scene(p.to_str().unwrap(), &["extensions.additive_rolling_resistance.wc=-0.1".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("extensions.additive_rolling_resistance.wc"));
    let p2 = tmp_scene("wc10.ron", "(name: \"x\", composition: (cox_wt: 90.0, wc_wt: 10.0))");
    let e = load_scene(p2.to_str().unwrap(), &["extensions.matrix_friction_per_wt.wc=-0.2".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("extensions.matrix_friction_per_wt.wc"));
    assert!(e.to_string().contains("must be finite and > 0, got -1"), "{e}");
    let ls = load_scene(p2.to_str().unwrap(), &["extensions.matrix_friction_per_wt.wc=0.05".into()], None).unwrap();
    assert_eq!(gpu_dem::specimen::friction_factor(&ls), 1.5);
    // a speed ramp must end before the travel cap
    let e = load_scene(
        p.to_str().unwrap(),
        &["bending.max_deflection_m=2e-4".into(), "bending.ramp_travel_m=3e-4".into()],
        None,
    )
    .unwrap_err();
    assert_eq!(e.field.as_deref(), Some("bending.ramp_travel_m"));
    assert!(e.to_string().contains("max_deflection_m = 0.0002 m"), "{e}");
    let e = load_scene(p.to_str().unwrap(), &["compression.ramp_strain=-0.001".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("compression.ramp_strain"));
    // the E fit's force window: both 0 (the default) or 0 <= from < to
    let e = load_scene(p.to_str().unwrap(), &["bending.e_fit_from_n=2e4".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("bending.e_fit_to_n"));
    assert!(e.to_string().contains("0 <= e_fit_from_n < e_fit_to_n"), "{e}");
    let e = load_scene(p.to_str().unwrap(), &["bending.e_fit_from_n=-1".into(), "bending.e_fit_to_n=4e4".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("bending.e_fit_from_n"));
    let ls = load_scene(p.to_str().unwrap(), &["bending.e_fit_to_n=4e4".into()], None).unwrap();
    assert_eq!(ls.scene.bending.e_fit_window_n(), Some([0.0, 4e4]));
    assert_eq!(load_scene(p.to_str().unwrap(), &[], None).unwrap().scene.bending.e_fit_window_n(), None);
}

#[test]
fn field_line_lookup() {
    let text = "(\n  a: (x: 1),\n  b: (\n    x: 2,\n  ),\n)";
    assert_eq!(find_field_line(text, "b.x"), Some(4));
    assert_eq!(find_field_line(text, "a.x"), Some(2));
    // a comment that quotes a field is not the field; a string that looks like a comment is a string
    let text = "// bending: (speed_m_s: 1)\n(\n  /* b: (x: 0),\n  */ name: \"a//b\",\n  b: (\n    x: 2,\n  ),\n)";
    assert_eq!(find_field_line(text, "b.x"), Some(6));
    assert_eq!(find_field_line(text, "name"), Some(4));
    let text = "(\n  // bending.speed_m_s: 1\n  bending: (\n    // speed_m_s: 0.1,\n    speed_m_s: -1.0,\n  ),\n)";
    assert_eq!(find_field_line(text, "bending.speed_m_s"), Some(5));
    // raw strings and char literals are not comments nor unclosed strings
    let text = "(\n  name: r\"C:\\dir\\\",\n  q: r#\"a \" // b\"#,\n  c: '\"',\n  // x: 0\n  x: 1,\n)";
    assert_eq!(find_field_line(text, "x"), Some(6));
}

/// The scene's own file and line name a material table that is not there.
#[test]
fn missing_material_table_names_the_scene_line_and_field() {
    let p = tmp_scene(
        "nomat.ron",
        "(\n    name: \"x\",\n    // the table\n    materials: \"nosuch.ron\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n)\n",
    );
    let e = load_scene(p.to_str().unwrap(), &[], None).unwrap_err();
    assert_eq!((e.line, e.field.as_deref()), (Some(4), Some("materials")), "{e}");
    assert!(
        e.to_string().contains("nomat.ron:4: field `materials`") && e.to_string().contains("nosuch.ron"),
        "{e}"
    );
    let p = tmp_scene("mat-set.ron", "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0))");
    let e = load_scene(p.to_str().unwrap(), &["materials=nosuch.ron".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("materials"), "{e}");
    assert!(e.file.ends_with("mat-set.ron (after --set)"), "{e}");
}

/// A particle kind the engine does not know and a pair given under both spellings are errors,
/// not entries dropped or chosen between without a word.
#[test]
fn unknown_kinds_and_doubled_pairs_in_the_material_table() {
    let m = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")).unwrap();
    let mats: gpu_dem::material::Materials = ron::from_str(&m).unwrap();
    let mut extra = mats.clone();
    extra.particles.insert("Fe".into(), mats.particles["Co"].clone());
    let (f, msg) = extra.table().unwrap_err();
    assert_eq!(f, "particles.Fe");
    assert!(msg.contains("unknown particle kind"), "{msg}");
    let mut twice = mats.clone();
    twice.pairs.insert("WC-Co".into(), mats.pairs["Co-WC"].clone());
    let (f, msg) = twice.table().unwrap_err();
    assert_eq!(f, "pairs.Co-WC");
    assert!(msg.contains("given twice, as Co-WC and as WC-Co"), "{msg}");
}

/// A radius too large for the specimen is refused by field, at the scene's resolution when the
/// scene is read and at a coarser one when the specimen is built (it panicked in genesis before).
#[test]
fn a_radius_too_large_for_the_specimen_is_refused() {
    let e = err_of(
        "huge.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (\n        mean_radius_m: 0.001,\n    ),\n)\n",
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(5), Some("specimen.mean_radius_m")), "{e}");
    assert!(
        e.message.contains("too large for the specimen") && e.message.contains("at full resolution"),
        "{e}"
    );
    // a mean radius of 0.2 mm: 14 of the largest diameters across the 6 mm sides at full size, 2.4 at coarse (x6)
    let p = tmp_scene(
        "big.ron",
        "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0), specimen: (mean_radius_m: 2e-4))",
    );
    let ls = load_scene(p.to_str().unwrap(), &[], None).unwrap();
    let e = gpu_dem::specimen::build(&ls, gpu_dem::specimen::SpecimenShape::Bending, gpu_dem::scene::Resolution::Coarse, 1).unwrap_err();
    let s = e.to_string();
    assert!(s.contains("specimen.mean_radius_m") && s.contains("at coarse resolution"), "{s}");
    // the error names the scene file and the side that is too thin
    assert!(s.contains("big.ron") && s.contains("bending.height_m"), "{s}");
    // a strain cap of 1 or more would drive the platens through each other
    let e = err_of(
        "strain.ron",
        "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0), compression: (max_strain: 1.0))",
    );
    assert_eq!(e.field.as_deref(), Some("compression.max_strain"), "{e}");
    let e = err_of("dt.ron", "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0), solver: (dt_s: inf))");
    assert_eq!(e.field.as_deref(), Some("solver.dt_s"), "{e}");
}

#[test]
fn bad_scene_writes_nothing() {
    let p = tmp_scene(
        "bad.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (porosity: -1.0),\n)\n",
    );
    let err = fails_writing_nothing("bad", &["specimen", "--scene", p.to_str().unwrap(), "--resolution", "coarse", "--quiet"]);
    assert!(err.contains("bad.ron:4") && err.contains("specimen.porosity"), "{err}");
    // a bad flag too
    let st = std::process::Command::new(crate::common::gpu_dem_exe())
        .args(["bending", "--resolution", "tiny"])
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("tiny"));
}

/// The arguments of a quiet coarse coX100 `test` on the CPU path with one `--set`.
fn coarse_cpu<'a>(test: &'a str, set: &'a str) -> [&'a str; 10] {
    [test, "--scene", "coX100", "--resolution", "coarse", "--backend", "cpu", "--quiet", "--set", set]
}

/// A fixed time step above the specimen's critical step is refused before the run, naming the
/// field, and nothing is written.
#[test]
fn time_step_above_critical_is_refused_and_writes_nothing() {
    let base = coarse_cpu("compression", "solver.dt_s=1e-6");
    // plain, and with checkpoints: the refused run makes no folder either
    for (tag, extra) in [("dt", &[][..]), ("dt-ck", &["--checkpoint-every", "100"][..])] {
        let err = fails_writing_nothing(tag, &[&base[..], extra].concat());
        assert!(err.contains("solver.dt_s") && err.contains("critical time step"), "{tag}: {err}");
    }
}

/// A `--hold-out` composition the measured file does not hold is refused before any simulation
/// (a typo would otherwise fit the rows it meant to hold out), and nothing is written.
#[test]
fn diagnose_hold_out_must_name_a_composition_of_the_file() {
    let err = fails_writing_nothing(
        "holdout",
        &[
            "diagnose",
            "--measured",
            "data/chen2018-measured.csv",
            "--hold-out",
            "CoX90-WC5-Ni5,CoX85-WC15",
            "--quiet",
        ],
    );
    assert!(
        err.contains("--hold-out") && err.contains("CoX85-WC15") && err.contains("chen2018-measured.csv"),
        "{err}"
    );
}

/// `--compression-seeds 0` is refused by name before any simulation, and nothing is written.
#[test]
fn zero_compression_seeds_are_refused() {
    let err = fails_writing_nothing(
        "cseeds",
        &["calibrate", "--measured", "data/chen2018-measured.csv", "--compression-seeds", "0", "--quiet"],
    );
    assert!(err.contains("--compression-seeds must be at least 1"), "{err}");
}

/// Runs the binary in the project root with `args` and `--out OUT` appended (OUT a fresh temporary
/// path named after `tag`), expects a failure that wrote nothing, and returns its stderr.
fn fails_writing_nothing(tag: &str, args: &[&str]) -> String {
    let out = std::env::temp_dir().join(format!("gpu-dem-{tag}-out-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let st = crate::common::gpu_dem_out(args, &out);
    assert!(!st.status.success(), "{args:?} succeeded");
    assert!(!out.exists(), "output written despite the error");
    String::from_utf8_lossy(&st.stderr).to_string()
}

#[test]
fn zero_ensemble_is_refused() {
    let err = fails_writing_nothing(
        "ensemble",
        &["calibrate", "--measured", "data/chen2018-measured.csv", "--ensemble", "0", "--quiet"],
    );
    assert!(err.contains("--ensemble must be at least 1"), "{err}");
}

/// `diagnose --relinearise-keep-aicc` below zero is refused by name before any simulation, and
/// nothing is written.
#[test]
fn negative_relinearise_keep_aicc_is_refused() {
    let err = fails_writing_nothing(
        "relinkeep",
        &["diagnose", "--measured", "data/chen2018-measured.csv", "--relinearise-keep-aicc=-1", "--quiet"],
    );
    assert!(err.contains("--relinearise-keep-aicc must be >= 0"), "{err}");
}

/// `diagnose --via` must name a cheaper resolution than `--resolution`: refused by name before
/// any simulation, and nothing is written.
#[test]
fn diagnose_via_a_finer_or_equal_resolution_is_refused() {
    for (tag, res, via) in [("via-same", "coarse", "coarse"), ("via-finer", "coarse", "quick")] {
        let err = fails_writing_nothing(
            tag,
            &[
                "diagnose",
                "--measured",
                "data/chen2018-measured.csv",
                "--resolution",
                res,
                "--via",
                via,
                "--quiet",
            ],
        );
        assert!(
            err.contains(&format!("--via {via}: must be a cheaper resolution than --resolution {res}")),
            "{err}"
        );
    }
    // rounds need --via, and 1 to 5 of them
    let base = ["diagnose", "--measured", "data/chen2018-measured.csv", "--resolution", "quick", "--quiet"];
    let err = fails_writing_nothing("via-rounds-alone", &[&base[..], &["--via-rounds", "2"]].concat());
    assert!(err.contains("--via-rounds") && err.contains("--via <VIA>"), "{err}");
    let err = fails_writing_nothing("via-rounds-0", &[&base[..], &["--via", "coarse", "--via-rounds", "0"]].concat());
    assert!(err.contains("--via-rounds"), "{err}");
}

/// A RON parse error names the field written on its line (or the field its message names), by
/// its whole path (the sections and map entries around it), beside the file and the line.
#[test]
fn parse_errors_name_the_field() {
    let e = err_of(
        "typed.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    specimen: (\n        mean_radius_m: \"24e-6\",\n    ),\n)\n",
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(5), Some("specimen.mean_radius_m")), "{e}");
    assert!(e.to_string().starts_with(&format!("{}:5: field `specimen.mean_radius_m`: ", e.file)), "{e}");
    let e = err_of(
        "int.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    bending: (sample_every: 50.5),\n)\n",
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(4), Some("bending.sample_every")), "{e}");
    // a field the file lacks is named by the message
    let e = err_of("nowc.ron", "(\n    name: \"x\",\n    composition: (cox_wt: 100.0),\n)\n");
    assert_eq!(e.field.as_deref(), Some("composition.wc_wt"), "{e}");
    // an unknown key keeps its name
    let e = err_of(
        "unknown2.ron",
        "(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    solver: (dampin: 0.7),\n)\n",
    );
    assert_eq!((e.line, e.field.as_deref()), (Some(4), Some("solver.dampin")), "{e}");
    // a field missing from a material table's entry names the entry: `pairs.Co-Co.` or
    // `particles.Co.`, not the bare field that every entry has; a comment quoting a key is no key
    let m = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")).unwrap();
    let dir = std::env::temp_dir().join(format!("gpu-dem-mat-field-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        (
            "parallel_bond_shear_strength_pa: 3.0e8),\n        \"WC-WC\"",
            "),\n        // \"Co-Ni\": (\n        \"WC-WC\"",
            "pairs.Co-Co.parallel_bond_shear_strength_pa",
        ),
        ("modulus_pa: 8.0e11, friction: 0.05)", "modulus_pa: 8.0e11)", "particles.WC.friction"),
        (
            "\"Ni-Ni\": (contact_bond_normal_strength_pa",
            "\"Ni-Ni\": (contact_bond_strength_pa",
            "pairs.Ni-Ni.contact_bond_strength_pa",
        ),
    ];
    for (k, (from, to, field)) in cases.iter().enumerate() {
        let text = m.replacen(from, to, 1);
        assert_ne!(text, m, "case {k}: the table did not change");
        let p = dir.join(format!("m{k}.ron"));
        std::fs::write(&p, &text).unwrap();
        let e = gpu_dem::scene::load_materials(&p).unwrap_err();
        assert_eq!(e.field.as_deref(), Some(*field), "{e}");
        assert!(e.to_string().contains(&format!("field `{field}`")), "{e}");
    }
}

/// The additive porosity and the wall friction coefficients are range-checked with the scene, by
/// field, instead of failing in genesis (porosity 1 or more) or being ignored (below 0).
#[test]
fn additive_porosity_and_wall_friction_ranges() {
    let p = tmp_scene("wc10p.ron", "(name: \"x\", composition: (cox_wt: 90.0, wc_wt: 10.0))");
    let path = p.to_str().unwrap();
    let e = load_scene(path, &["extensions.additive_porosity_per_wt.wc=-0.001".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("extensions.additive_porosity_per_wt.wc"));
    assert!(e.to_string().contains(">= 0"), "{e}");
    // 0.08 + 0.1 x 10 = 1.08
    let e = load_scene(path, &["extensions.additive_porosity_per_wt.wc=0.1".into()], None).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("extensions.additive_porosity_per_wt.wc"));
    assert!(e.to_string().contains("below 1, got 1.08"), "{e}");
    let e = load_scene(
        path,
        &[
            "extensions.additive_porosity_per_wt.ni=0.5".into(),
            "composition.ni_wt=10".into(),
            "composition.cox_wt=80".into(),
        ],
        None,
    )
    .unwrap_err();
    assert_eq!(e.field.as_deref(), Some("extensions.additive_porosity_per_wt.ni"), "{e}");
    // a coefficient of an additive the composition lacks adds nothing and is accepted
    let ls = load_scene(path, &["extensions.additive_porosity_per_wt.ni=0.5".into()], None).unwrap();
    assert_eq!(gpu_dem::specimen::effective_porosity(&ls), 0.08);
    for f in ["bending.roller_friction", "compression.platen_friction"] {
        let e = load_scene(path, &[format!("{f}=-0.1")], None).unwrap_err();
        assert_eq!(e.field.as_deref(), Some(f), "{e}");
        assert!(load_scene(path, &[format!("{f}=0.3")], None).is_ok());
    }
}

/// The extensions' lower bounds are one table: the scene check refuses a value below its bound or
/// not finite and accepts the bound itself, and calibration's default bounds for the same path
/// start there (other scene values are unbounded).
#[test]
fn extension_ranges_are_one_table() {
    use gpu_dem::calibrate::params::Param;
    let p = tmp_scene("wc5ni5.ron", "(name: \"x\", composition: (cox_wt: 90.0, wc_wt: 5.0, ni_wt: 5.0))");
    let path = p.to_str().unwrap();
    for b in &gpu_dem::scene::EXTENSION_LOWER_BOUNDS {
        let e = load_scene(path, &[format!("{}={}", b.path, b.lowest - 0.5)], None).unwrap_err();
        assert_eq!(e.field.as_deref(), Some(b.path), "{e}");
        assert!(e.to_string().contains(&format!("must be finite and >= {}", b.lowest)), "{e}");
        // not finite, from a scene file (`--set` takes finite numbers only)
        let keys: Vec<&str> = b.path.split('.').collect();
        for bad in ["inf", "NaN"] {
            let mut v = bad.to_string();
            for k in keys.iter().rev() {
                v = format!("({k}: {v})");
            }
            let text = format!("(name: \"x\", composition: (cox_wt: 90.0, wc_wt: 5.0, ni_wt: 5.0), {})", &v[1..v.len() - 1]);
            let sc = parse_scene(&text, "x.ron").unwrap_or_else(|e| panic!("{text}: {e}"));
            let (f, m) = sc.validate().unwrap_err();
            assert_eq!(f, b.path, "{text}: {m}");
            assert!(m.contains(&format!("must be finite and >= {}", b.lowest)), "{m}");
        }
        let ls = load_scene(path, &[format!("{}={}", b.path, b.lowest)], None).unwrap();
        assert_eq!((b.get)(&ls.scene.extensions), b.lowest, "{}", b.path);
        assert_eq!(Param::Scene(b.path.into()).default_bounds(2.0, 10.0), (b.lowest, f64::INFINITY), "{}", b.path);
    }
    let lo = Param::Scene("bending.speed_m_s".into()).default_bounds(0.1, 10.0);
    assert_eq!(lo, (f64::NEG_INFINITY, f64::INFINITY));
}

/// calibrate and validate refuse an explicit `--hold-out` that names no composition of the file,
/// as diagnose does; the fitting commands refuse a zero finite-difference step, fallback sigma and
/// worker count by name; synth refuses non-finite noise; nothing is written.
#[test]
fn fitting_flags_are_checked_before_any_simulation() {
    let cal = ["calibrate", "--measured", "data/chen2018-measured.csv", "--quiet"];
    let err = fails_writing_nothing("cal-holdout", &[&cal[..], &["--hold-out", "CoX85-WC15"]].concat());
    assert!(
        err.contains("--hold-out: `CoX85-WC15` matches no composition of data/chen2018-measured.csv"),
        "{err}"
    );
    let err = fails_writing_nothing("cal-fd", &[&cal[..], &["--fd-step", "0"]].concat());
    assert!(err.contains("--fd-step must be a finite step > 0"), "{err}");
    let err = fails_writing_nothing("cal-std", &[&cal[..], &["--std-fallback", "0"]].concat());
    assert!(err.contains("--std-fallback must be a finite relative sigma > 0"), "{err}");
    let err = fails_writing_nothing("cal-ztol", &[&cal[..], &["--z-tol", "-0.5"]].concat());
    assert!(err.contains("--z-tol must be a finite tolerance > 0, not -0.5"), "{err}");
    let diag = ["diagnose", "--measured", "data/chen2018-measured.csv", "--quiet"];
    let err = fails_writing_nothing("diag-gain", &[&diag[..], &["--min-gain", "-1"]].concat());
    assert!(err.contains("--min-gain must be a relative reduction in [0, 1), not -1"), "{err}");
    let err = fails_writing_nothing("diag-aicc", &[&diag[..], &["--min-delta-aicc", "NaN"]].concat());
    assert!(err.contains("--min-delta-aicc must be a finite number >= 0"), "{err}");
    let err = fails_writing_nothing("cal-threads", &[&cal[..], &["--threads", "0"]].concat());
    assert!(err.contains("--threads must be at least 1"), "{err}");
    let err = fails_writing_nothing("cal-via-rounds", &[&cal[..], &["--via-rounds", "2"]].concat());
    assert!(err.contains("--via-rounds") && err.contains("--via <VIA>"), "{err}");
    let err = fails_writing_nothing(
        "val-holdout",
        &[
            "validate",
            "--materials",
            "scenes/materials.ron",
            "--measured",
            "data/chen2018-measured.csv",
            "--hold-out",
            "CoX85-WC15",
            "--quiet",
        ],
    );
    assert!(err.contains("--hold-out: `CoX85-WC15`"), "{err}");
    // a file without the paper's Table 8 and no --hold-out leaves nothing to predict: an error, no empty report
    let err = fails_writing_nothing(
        "val-nothing",
        &[
            "validate",
            "--materials",
            "scenes/materials.ron",
            "--measured",
            "docs/diagnosis/paper-coarse/fitted-rows.csv",
            "--quiet",
        ],
    );
    assert!(
        err.contains("docs/diagnosis/paper-coarse/fitted-rows.csv: nothing to validate") && err.contains("not in the paper's Table 8"),
        "{err}"
    );
    let err = fails_writing_nothing(
        "diag-fd",
        &["diagnose", "--measured", "data/chen2018-measured.csv", "--fd-step=-0.1", "--quiet"],
    );
    assert!(err.contains("--fd-step must be a finite step > 0"), "{err}");
    let err = fails_writing_nothing("synth-inf", &["synth", "--hide", "weak-interface=0.7", "--noise-pct", "inf", "--quiet"]);
    assert!(err.contains("--noise-pct must be a number from 0 to 100"), "{err}");
    let err = fails_writing_nothing("synth-big", &["synth", "--hide", "weak-interface=0.7", "--noise-pct", "150", "--quiet"]);
    assert!(err.contains("--noise-pct must be a number from 0 to 100") && err.contains("not 150"), "{err}");
    // negative numbers reach the range checks, written with or without `=`
    let err = fails_writing_nothing("synth-neg", &["synth", "--hide", "weak-interface=0.7", "--noise-pct", "-1", "--quiet"]);
    assert!(err.contains("--noise-pct must be a number from 0 to 100") && err.contains("not -1"), "{err}");
    // a sample longer than half the travel cap: refused once the time step is known, before loading
    let err = fails_writing_nothing("bend-sample", &coarse_cpu("bending", "bending.sample_every=100000000"));
    assert!(
        err.contains("bending.sample_every = 100000000") && err.contains("bending.max_deflection_m = 0.006 m"),
        "{err}"
    );
    let err = fails_writing_nothing("bend-log", &["bending", "--scene", "coX100", "--log-every", "-1", "--quiet"]);
    assert!(err.contains("--log-every: must be a number of seconds >= 0"), "{err}");
    let err = fails_writing_nothing("rate-neg", &["rate-study", "--scene", "coX100", "--speeds", "-1,0.1", "--quiet"]);
    assert!(err.contains("--speeds: every speed must be a positive number of m/s, got -1"), "{err}");
    // a hidden value is checked as a scene value of its own flag, before any simulation
    let err = fails_writing_nothing("synth-path", &["synth", "--hide", "nosuch.field=1", "--quiet"]);
    assert!(err.contains("--hide nosuch.field=1: unknown field `nosuch`") && !err.contains("--set"), "{err}");
    let err = fails_writing_nothing("synth-range", &["synth", "--hide", "weak-interface=-1", "--quiet"]);
    assert!(
        err.contains("--hide extensions.interface_strength_factor.wc=-1: field `extensions.interface_strength_factor.wc`"),
        "{err}"
    );
}

/// The drop holds are range-checked by field: not negative and shorter than the test's
/// travel cap (a hold as long as the cap would make the force-drop rule unreachable).
#[test]
fn drop_holds_are_range_checked() {
    let p = tmp_scene("hold.ron", "(name: \"x\", composition: (cox_wt: 100.0, wc_wt: 0.0))");
    let path = p.to_str().unwrap();
    for (f, bad, good) in [
        ("bending.drop_hold_m", ["-1e-5", "6e-3", "1"], "5e-5"),
        ("compression.drop_hold_strain", ["-0.001", "0.4", "2"], "0.002"),
    ] {
        for b in bad {
            let e = load_scene(path, &[format!("{f}={b}")], None).unwrap_err();
            assert_eq!(e.field.as_deref(), Some(f), "{f}={b}: {e}");
            assert!(e.to_string().contains("must be in [0, max_"), "{e}");
        }
        assert!(load_scene(path, &[format!("{f}={good}")], None).is_ok(), "{f}={good}");
    }
}

/// A beam that has not failed at its travel cap gives only a lower bound of its TRS: the lab run
/// marks it (`no_failure_within_cap`), and a fitting command refuses it by the cap's field
/// instead of using it (`predict` fails, and its `--out` file records the error with no value).
/// The tests' 12 x 3 mm CoX100 beam peaks at about 1.1 mm; capped at 0.2 mm it has not failed,
/// and with the default cap it fails and is not marked.
#[test]
fn a_beam_unfailed_at_its_cap_is_marked_and_refused_by_the_fitting_commands() {
    use gpu_dem::lab::job::{self, Test};
    let small = gpu_dem::calibrate::eval::small_specimen_sets();
    let capped: Vec<String> = small.iter().cloned().chain(["bending.max_deflection_m=2e-4".to_string()]).collect();
    let run = |sets: &[String]| {
        let ls = load_scene("coX100", sets, None).unwrap();
        job::run_job(
            &ls,
            Test::Bending,
            gpu_dem::scene::Resolution::Coarse,
            1,
            &crate::common::one_thread_solver,
            true,
        )
        .unwrap()
        .run
    };
    let r = run(&capped);
    assert_eq!(r.stop, gpu_dem::lab::StopReason::DisplacementCap);
    assert!(r.no_failure_within_cap);
    let r = run(&small);
    assert_eq!(r.stop, gpu_dem::lab::StopReason::ForceDrop);
    assert!(!r.no_failure_within_cap);
    let mut args = vec![
        "predict",
        "--materials",
        "scenes/materials.ron",
        "--composition",
        "cox=100",
        "--resolution",
        "coarse",
        "--seeds",
        "1",
        "--quiet",
    ];
    for s in &capped {
        args.extend(["--set", s.as_str()]);
    }
    let out = std::env::temp_dir().join(format!("gpu-dem-unfailed-cap-{}.json", std::process::id()));
    let _ = std::fs::remove_file(&out);
    let st = crate::common::gpu_dem_out(&args, &out);
    let refusal = "no failure within the travel cap (bending.max_deflection_m = 0.0002 m)";
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(!st.status.success(), "{args:?} succeeded");
    assert!(err.contains(refusal), "{err}");
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    assert!(p["error"].as_str().is_some_and(|e| e.contains(refusal)), "{p}");
    assert_eq!(p["properties"].as_array().map(|v| v.len()), Some(0), "{p}");
}

/// An output path that cannot be written is refused before any simulation: a folder that is a
/// file, a folder or file below a file; the file in the way is left as it was.
#[test]
fn an_unwritable_out_is_refused_before_any_simulation() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-out-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, "keep").unwrap();
    let below = file.join("sub");
    let run = |args: &[&str], out: &std::path::Path| {
        let o = std::process::Command::new(crate::common::gpu_dem_exe())
            .args(args)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let err = run(&["bending", "--scene", "coX100", "--resolution", "coarse", "--quiet"], &file);
    assert!(err.contains("is a file, not a folder"), "{err}");
    let err = run(&["compression", "--scene", "coX100", "--resolution", "coarse", "--quiet"], &below);
    assert!(err.contains("is a file, so no folder can be made below it"), "{err}");
    let err = run(&["diagnose", "--measured", "data/chen2018-measured.csv", "--quiet"], &below);
    assert!(err.contains("is a file, so no folder can be made below it"), "{err}");
    let err = run(&["calibrate", "--measured", "data/chen2018-measured.csv", "--quiet"], &below.join("x.ron"));
    assert!(err.contains("is a file, so no folder can be made below it"), "{err}");
    let err = run(&["synth", "--hide", "weak-interface=0.7", "--quiet"], &dir);
    assert!(err.contains("is a folder, not a file"), "{err}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "only the file in the way is there");
}

/// `bending.load_roller_friction` is optional: absent it is the rollers' friction, a scene gives it
/// bare or as `Some(..)`, `--set` gives it as a number, and a negative one names its line and field.
#[test]
fn load_roller_friction_is_optional_and_checked() {
    let scene =
        |b: &str| format!("(\n    name: \"x\",\n    composition: (cox_wt: 100.0, wc_wt: 0.0),\n    bending: (\n        roller_friction: 0.1,\n{b}    ),\n)\n");
    let p = tmp_scene("lrf-absent.ron", &scene(""));
    assert_eq!(load_scene(p.to_str().unwrap(), &[], None).unwrap().scene.bending.load_roller_friction, None);
    for (name, line) in [
        ("lrf-bare.ron", "        load_roller_friction: 0.4,\n"),
        ("lrf-some.ron", "        load_roller_friction: Some(0.4),\n"),
    ] {
        let p = tmp_scene(name, &scene(line));
        assert_eq!(
            load_scene(p.to_str().unwrap(), &[], None).unwrap().scene.bending.load_roller_friction,
            Some(0.4),
            "{name}"
        );
    }
    let p = tmp_scene("lrf-set.ron", &scene(""));
    let ls = load_scene(p.to_str().unwrap(), &["bending.load_roller_friction=0.25".into()], None).unwrap();
    assert_eq!(ls.scene.bending.load_roller_friction, Some(0.25));
    let e = err_of("lrf-neg.ron", &scene("        load_roller_friction: -0.2,\n"));
    assert_eq!(e.line, Some(6), "{e}");
    assert_eq!(e.field.as_deref(), Some("bending.load_roller_friction"), "{e}");
}

/// Inputs that were once accepted and then panicked, wrapped, or were turned into something else
/// without a word: each is refused by name before any simulation, and nothing is written.
#[test]
fn sizes_seeds_names_and_duplicates_are_refused() {
    let pred = ["predict", "--materials", "scenes/materials.ron", "--composition", "cox=100", "--quiet"];
    let err = fails_writing_nothing("huge-seeds", &[&pred[..], &["--seeds", "4611686018427387904"]].concat());
    assert!(err.contains("--seeds 4611686018427387904: at most 10000 specimens"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let err = fails_writing_nothing("seeds-and-list", &[&pred[..], &["--seeds", "2", "--seed-list", "5,6"]].concat());
    assert!(err.contains("--seeds and --seed-list both given"), "{err}");
    let err = fails_writing_nothing("seed-twice", &[&pred[..], &["--seed-list", "5,5"]].concat());
    assert!(err.contains("--seed-list names seed 5 twice"), "{err}");
    let err = fails_writing_nothing(
        "rate-wrap",
        &["rate-study", "--backend", "cpu", "--seed", "18446744073709551615", "--seeds", "2", "--quiet"],
    );
    assert!(err.contains("pass the largest seed"), "{err}");
    // the paper's count rule (additive particles = wt% / 70%) cannot hold more than 70 wt% additives
    let err = fails_writing_nothing(
        "cox20",
        &["predict", "--materials", "scenes/materials.ron", "--composition", "cox=20,wc=80", "--quiet"],
    );
    assert!(err.contains("composition.wc_wt") && err.contains("at most 70 wt%"), "{err}");
    let spec = ["specimen", "--resolution", "coarse", "--shape", "compression", "--quiet"];
    let err = fails_writing_nothing("tiny-radius", &[&spec[..], &["--set", "specimen.mean_radius_m=1e-300"]].concat());
    assert!(err.contains("specimen.mean_radius_m") && err.contains("more than the 20000000"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let err = fails_writing_nothing(
        "hex-huge",
        &[
            &spec[..],
            &[
                "--set",
                "specimen.packing=Hexagonal",
                "--set",
                "specimen.columns=100000",
                "--set",
                "specimen.rows=100000",
            ],
        ]
        .concat(),
    );
    assert!(err.contains("specimen.columns / specimen.rows"), "{err}");
    let err = fails_writing_nothing("floaters", &[&spec[..], &["--set", "specimen.floater_min_contacts=1000"]].concat());
    assert!(err.contains("specimen.floater_min_contacts") && err.contains("removed 508 of the 508"), "{err}");
    let err = fails_writing_nothing("name-escape", &[&spec[..], &["--set", "name=../../escaped"]].concat());
    assert!(err.contains("field `name`"), "{err}");
    let err = fails_writing_nothing("name-empty", &[&spec[..], &["--set", "name="]].concat());
    assert!(err.contains("field `name`"), "{err}");
    // a material entry given twice is an error on the second one's line, not the last one winning
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")).unwrap();
    let line = text.lines().position(|l| l.trim_start().starts_with("\"Co\":")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let again = "        \"Co\": (density_kg_m3: 1.0, modulus_pa: 1.3e10, friction: 0.8),";
    lines.insert(line + 1, again);
    let dir = std::env::temp_dir().join(format!("gpu-dem-dup-materials-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = dir.join("dup.ron");
    std::fs::write(&m, lines.join("\n")).unwrap();
    let err = fails_writing_nothing("dup-materials", &[&spec[..], &["--materials", m.to_str().unwrap()]].concat());
    assert!(err.contains(&format!("dup.ron:{}: `Co` is given twice", line + 2)), "{err}");
    // calibrate: a bound on a parameter no step frees, a bound or a free given twice
    let cal = ["calibrate", "--measured", "data/chen2018-measured.csv", "--quiet"];
    let err = fails_writing_nothing("bound-unfree", &[&cal[..], &["--bound", "particles.Ni.friction=0.1:0.9"]].concat());
    assert!(err.contains("--bound particles.Ni.friction: not a free parameter of any step"), "{err}");
    let err = fails_writing_nothing(
        "free-twice",
        &[&cal[..], &["--free", "particles.WC.friction@R2", "--free", "particles.WC.friction@R2"]].concat(),
    );
    assert!(err.contains("--free particles.WC.friction: already free in step R2"), "{err}");
}

/// An atomic write that fails (here a folder stands where the file should go) leaves no
/// temporary file behind, and the folder is untouched.
#[test]
fn a_failed_atomic_write_leaves_no_temporary_file() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-atomic-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("x")).unwrap();
    assert!(gpu_dem::report::write_atomic(&dir.join("x"), b"1").is_err());
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, vec!["x".to_string()]);
    assert!(dir.join("x").is_dir());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A default run folder is reserved when it is chosen: two commands started side by side get two
/// folders, and a command that fails leaves no empty one behind (its own reservations only).
#[test]
fn default_run_folders_are_reserved_and_released() {
    let prefix = format!("reserve-test-{}", std::process::id());
    let a = gpu_dem::report::new_run_dir(&prefix);
    let b = gpu_dem::report::new_run_dir(&prefix);
    assert_ne!(a, b);
    assert!(a.is_dir() && b.is_dir());
    std::fs::write(b.join("result.json"), b"{}").unwrap();
    gpu_dem::report::release_reserved_dirs(true);
    assert!(!a.exists(), "an empty reserved folder is left");
    assert!(b.join("result.json").exists(), "a folder with results was removed");
    let _ = std::fs::remove_dir_all(&b);
}

/// A command writing into a folder used before removes the earlier set's summary first and the
/// earlier files it will not write again: `specimen --vtk` then `specimen` leaves no VTK file,
/// and the rate study's pattern takes only its own curves.
#[test]
fn a_reused_folder_keeps_no_file_of_the_earlier_set() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-reuse-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["specimen", "--scene", "coX100", "--resolution", "coarse", "--quiet", "--out", d];
        args.extend_from_slice(extra);
        let o = std::process::Command::new(crate::common::gpu_dem_exe()).args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["--vtk"]);
    assert!(dir.join("particles.vtk").exists() && dir.join("bonds.vtk").exists());
    run(&[]);
    assert!(
        !dir.join("particles.vtk").exists() && !dir.join("bonds.vtk").exists(),
        "the earlier run's VTK files are left"
    );
    assert!(dir.join("specimen.json").exists() && dir.join("specimen.png").exists());
    // the pattern form
    for f in ["rate.json", "curve-0.1.csv", "curve-0.4-s2.csv", "curve.csv", "notes.txt"] {
        std::fs::write(dir.join(f), b"x").unwrap();
    }
    // without the summary nothing goes
    std::fs::remove_file(dir.join("rate.json")).unwrap();
    gpu_dem::report::remove_earlier_set(&dir, "rate.json", &["curve-*.csv"]).unwrap();
    assert!(dir.join("curve-0.1.csv").exists(), "a folder without an earlier study lost a file");
    std::fs::write(dir.join("rate.json"), b"x").unwrap();
    gpu_dem::report::remove_earlier_set(&dir, "rate.json", &["curve-*.csv"]).unwrap();
    for (f, kept) in [
        ("rate.json", false),
        ("curve-0.1.csv", false),
        ("curve-0.4-s2.csv", false),
        ("curve.csv", true),
        ("notes.txt", true),
    ] {
        assert_eq!(dir.join(f).exists(), kept, "{f}");
    }
    // another command's set in the folder goes whole: a specimen run into a folder that holds a
    // bending run's files (and a rate study's) leaves only its own set, the checkpoint and
    // unrelated files
    for f in [
        "result.json",
        "curve.csv",
        "curve.png",
        "crack_peak.png",
        "crack_end.png",
        "broken_bonds.csv",
        "bonds_end.vtk",
        "checkpoint.bin",
        "rate.json",
        "rate.md",
        "curve-0.1.csv",
    ] {
        std::fs::write(dir.join(f), b"x").unwrap();
    }
    run(&[]);
    for (f, kept) in [
        ("specimen.json", true),
        ("specimen.png", true),
        ("result.json", false),
        ("curve.csv", false),
        ("curve.png", false),
        ("crack_peak.png", false),
        ("crack_end.png", false),
        ("broken_bonds.csv", false),
        ("bonds_end.vtk", false),
        ("rate.json", false),
        ("rate.md", false),
        ("curve-0.1.csv", false),
        ("checkpoint.bin", true),
        ("notes.txt", true),
    ] {
        assert_eq!(dir.join(f).exists(), kept, "after specimen over other sets: {f}");
    }
    // and the other way round: a folder's specimen set goes when a rate study's or a test's lands
    gpu_dem::report::remove_other_sets(&dir, "result.json").unwrap();
    assert!(
        !dir.join("specimen.json").exists() && !dir.join("specimen.png").exists(),
        "the specimen set is left"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scene with the CPU-only broken-pair law: `auto` takes the CPU path, `gpu` is refused by
/// name before any specimen is built; other scenes keep the choice.
#[test]
fn the_cpu_only_law_picks_its_backend() {
    use gpu_dem::cli::{backend_for, BackendChoice};
    let touching = load_scene("coX100", &["extensions.broken_pair_contact=Touching".into()], None).unwrap().scene;
    let plain = load_scene("coX100", &[], None).unwrap().scene;
    assert_eq!(backend_for(BackendChoice::Auto, &touching).unwrap(), BackendChoice::Cpu);
    assert_eq!(backend_for(BackendChoice::Cpu, &touching).unwrap(), BackendChoice::Cpu);
    let e = backend_for(BackendChoice::Gpu, &touching).unwrap_err().to_string();
    assert!(e.contains("--backend gpu") && e.contains("extensions.broken_pair_contact = Touching"), "{e}");
    for c in [BackendChoice::Auto, BackendChoice::Gpu, BackendChoice::Cpu] {
        assert_eq!(backend_for(c, &plain).unwrap(), c);
    }
}

/// A negative or fractional `--seed` is named as a bad seed (not taken for an unknown flag), and a
/// folder given as `--scene` is named as a folder; neither writes anything.
#[test]
fn bad_seeds_and_folder_scenes_are_named() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-bad-seed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |args: &[&str]| {
        let o = crate::common::gpu_dem_out(args, &dir);
        assert!(!o.status.success(), "{args:?} succeeded");
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    for s in ["-1", "1.5"] {
        let e = run(&["specimen", "--scene", "coX100", "--resolution", "coarse", "--seed", s]);
        assert!(e.contains("--seed") && e.contains("expected a whole number >= 0"), "{e}");
    }
    let e = run(&["specimen", "--scene", "scenes", "--resolution", "coarse"]);
    assert!(e.contains("scenes: is a folder, not a scene file"), "{e}");
    let e = run(&["specimen", "--scene", "./no-such-scene.ron", "--resolution", "coarse"]);
    assert!(e.contains("looked for ./no-such-scene.ron,"), "{e}");
    assert!(!dir.exists(), "a failed command wrote its folder");
}
