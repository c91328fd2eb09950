//! The RON scene schema, loading, `--set` overrides and validation with file/line/field errors.
//!
//! Every value carries its unit in its name (`_m`, `_pa`, `_m_s`, ...) or is a ratio. Every section
//! and field but `name` and the composition's `cox_wt` and `wc_wt` has a default, so a scene file
//! names only what differs (usually its composition).
//! Unknown keys are errors.

use crate::material::{Composition, CountConvention, MaterialTable, Materials};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A scene error, naming the file, the line (when known) and the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: {}{message}", line.map(|l| format!(":{l}")).unwrap_or_default(), field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default())]
pub struct SceneError {
    pub file: String,
    pub line: Option<usize>,
    pub field: Option<String>,
    pub message: String,
}

/// How the specimen's particles are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Packing {
    /// The paper's four-step genesis: random disks, radius growth, floater deletion, bonding.
    #[default]
    Random,
    /// A regular hexagonal (triangular) lattice of equal disks, for verification.
    Hexagonal,
}

/// Specimen genesis parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpecimenSpec {
    pub packing: Packing,
    /// Mean particle radius at full resolution, m (paper: 24 um).
    pub mean_radius_m: f64,
    /// R_max / R_min (paper: 1.13); radii are uniform in [R_min, R_max].
    pub radius_ratio: f64,
    /// Target porosity of the disk packing, 1 - (sum of disk areas) / (box area); the paper's 0.08.
    /// Above the densest packing of equal disks (0.093 porosity), so the packing has overlaps; see
    /// README, "Genesis".
    pub porosity: f64,
    /// Step 1 places the disks on the sites of a hexagonal lattice, each displaced at random by up
    /// to this fraction of the lattice spacing; 0 places them uniformly at random in the box.
    /// Jittered sites give the paper's mean coordination (5.6); uniform placement jams into an
    /// amorphous packing with coordination 4.4 (see README).
    pub lattice_jitter: f64,
    /// Hexagonal packing only: columns and rows of the lattice (0: as many as fit the box).
    pub columns: u32,
    pub rows: u32,
    /// Bonds are installed on pairs whose gap is below this fraction of the smaller radius.
    pub bond_gap_ratio: f64,
    /// Particles with fewer contacts than this are floaters and are deleted (paper step 3).
    pub floater_min_contacts: u32,
    /// Target mean unbalanced-force ratio of the balanced packing.
    pub balance_force_ratio: f64,
}

impl Default for SpecimenSpec {
    fn default() -> Self {
        SpecimenSpec {
            packing: Packing::Random,
            mean_radius_m: 24e-6,
            radius_ratio: 1.13,
            porosity: 0.08,
            lattice_jitter: 0.1,
            columns: 0,
            rows: 0,
            bond_gap_ratio: 0.1,
            floater_min_contacts: 3,
            balance_force_ratio: 1e-3,
        }
    }
}

/// Three-point bending (paper Section 3.3, Figure 6b).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BendingSpec {
    pub length_m: f64,
    pub height_m: f64,
    pub span_m: f64,
    /// Radius of the two supports and the loading roller, m.
    pub roller_radius_m: f64,
    pub roller_friction: f64,
    /// Friction of the loading roller alone (None: `roller_friction`). On frictionless rollers the
    /// beam is free to slide sideways, and it does (0.87 mm by the peak in the README's coarse
    /// beam); the top fibre at mid-span does not move sideways in a symmetric bending test, so a
    /// friction there pins the beam without restraining its bending (docs/LAB.md, "The beam
    /// slides on frictionless rollers").
    pub load_roller_friction: Option<f64>,
    /// Loading-roller speed, m/s (quasi-static default from the rate study in docs/).
    pub speed_m_s: f64,
    /// Stop when, after the peak, the force falls below this fraction of the peak.
    pub stop_force_fraction: f64,
    /// Stop at this roller travel, m. 6 mm by default (3 mm until 2026-12-23: beams with the
    /// calibrated tables peak at up to 3.5-4.6 mm, and under 3 mm their TRS was the force at the
    /// cap; a run that reaches the cap before its failure is reported as such).
    pub max_deflection_m: f64,
    /// The roller's speed ramps up linearly over this much travel, m (0: 1% of
    /// `max_deflection_m`). Default 3e-5 m, the bits of 1% of the 3 mm cap that was the default
    /// before 2026-12-23, so every test that stopped before 3 mm is the same run bit for bit.
    /// Being explicit, it does not follow a changed cap, so a capped run keeps the loading history
    /// (and with it E) of the whole test; set 0 and the ramp follows the cap again.
    pub ramp_travel_m: f64,
    /// A force drop ends the test only once the force has stayed below `stop_force_fraction` of
    /// the peak over this much roller travel, m (0: at the first sample below it). Set it where a
    /// local drop can recover (docs/LAB.md, "A drop that recovers").
    pub drop_hold_m: f64,
    /// The force window of the E fit, N (both 0: between 10% and 60% of the force at the first
    /// bond break). The first break comes at a lower force in a finer packing, so the default
    /// window is not the same part of the curve at every resolution; set both to fit the same
    /// forces everywhere (docs/LAB.md, the resolution study).
    pub e_fit_from_n: f64,
    pub e_fit_to_n: f64,
    /// Read the force back every this many steps.
    pub sample_every: u64,
}

impl BendingSpec {
    /// The E fit's force window, N, when the scene sets one.
    pub fn e_fit_window_n(&self) -> Option<[f64; 2]> {
        (self.e_fit_to_n > 0.0).then_some([self.e_fit_from_n, self.e_fit_to_n])
    }
}

/// What a drop hold of 0 means (the scene check's message).
const HOLD_ZERO: &str = "the first sample below the stop fraction ends the test";

impl Default for BendingSpec {
    fn default() -> Self {
        BendingSpec {
            length_m: 0.030,
            height_m: 0.006,
            span_m: 0.025,
            roller_radius_m: 1.0e-3,
            roller_friction: 0.0,
            load_roller_friction: None,
            speed_m_s: 0.1,
            stop_force_fraction: 0.6,
            max_deflection_m: 6.0e-3,
            ramp_travel_m: 3.0e-5,
            drop_hold_m: 0.0,
            e_fit_from_n: 0.0,
            e_fit_to_n: 0.0,
            sample_every: 50,
        }
    }
}

/// Uniaxial compression between rigid platens (Figure 6a).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompressionSpec {
    pub width_m: f64,
    pub height_m: f64,
    pub platen_friction: f64,
    /// Top-platen speed, m/s.
    pub speed_m_s: f64,
    pub stop_force_fraction: f64,
    /// Stop at this axial strain.
    pub max_strain: f64,
    /// The platen's speed ramps up linearly over this much axial strain (0: 1% of `max_strain`,
    /// about 0.004; an explicit 0.004 is that ramp to the last bit of the travel, not bit for bit).
    /// Set it when changing the cap, and in the longer run it is compared with, as for bending.
    pub ramp_strain: f64,
    /// A force drop ends the test only once the force has stayed below `stop_force_fraction` of
    /// the peak over this much axial strain of platen travel (0: at the first sample below it).
    pub drop_hold_strain: f64,
    pub sample_every: u64,
}

impl Default for CompressionSpec {
    fn default() -> Self {
        CompressionSpec {
            width_m: 0.006,
            height_m: 0.006,
            platen_friction: 0.0,
            speed_m_s: 0.1,
            stop_force_fraction: 0.7,
            max_strain: 0.4,
            ramp_strain: 0.0,
            drop_hold_strain: 0.0,
            sample_every: 50,
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSpec {
    /// Cundall local damping alpha.
    pub damping: f64,
    /// Time step = safety x critical step.
    pub dt_safety: f64,
    /// Fixed time step, s (0: derived from the stiffest contact).
    pub dt_s: f64,
    /// Per-particle density scaling (see physics::timestep).
    pub density_scaling: bool,
    /// The most density scaling may add, as a fraction of the specimen's total mass (and of its
    /// total rotational inertia): the target step is lowered below the median particle's where
    /// scaling to it would add more. A large value (100) removes the limit (the rule before
    /// 2026-12-21).
    pub max_added_mass: f64,
    /// Contact-detection skin as a fraction of the mean radius.
    pub skin_ratio: f64,
}

impl Default for SolverSpec {
    fn default() -> Self {
        SolverSpec {
            damping: 0.7,
            dt_safety: 0.8,
            dt_s: 0.0,
            density_scaling: true,
            max_added_mass: 0.1,
            skin_ratio: 0.3,
        }
    }
}

/// Per-additive pair of coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerAdditive {
    pub wc: f64,
    pub ni: f64,
}

impl Default for PerAdditive {
    fn default() -> Self {
        PerAdditive { wc: 0.0, ni: 0.0 }
    }
}

/// A lower bound the scene check holds an extension's value to (and finite).
pub struct LowerBound {
    /// The value's `--set` path.
    pub path: &'static str,
    pub lowest: f64,
    /// What the value is, for the error message.
    pub what: &'static str,
    pub get: fn(&Extensions) -> f64,
}

/// The extensions' values with a lower bound: [`Scene::validate`] checks them, and calibration's
/// default bounds (`calibrate::params::Param::default_bounds`) start from the same table, so a fit
/// never proposes a value the scene check refuses.
pub const EXTENSION_LOWER_BOUNDS: [LowerBound; 6] = [
    LowerBound {
        path: "extensions.additive_porosity_per_wt.wc",
        lowest: 0.0,
        what: "porosity per wt% (vacancies are cut, none added)",
        get: |e| e.additive_porosity_per_wt.wc,
    },
    LowerBound {
        path: "extensions.additive_porosity_per_wt.ni",
        lowest: 0.0,
        what: "porosity per wt% (vacancies are cut, none added)",
        get: |e| e.additive_porosity_per_wt.ni,
    },
    LowerBound {
        path: "extensions.additive_cluster_size",
        lowest: 1.0,
        what: "a mean cluster size in particles (1: random placement)",
        get: |e| e.additive_cluster_size,
    },
    LowerBound {
        path: "extensions.machine_compliance_per_gpa",
        lowest: 0.0,
        what: "a load-train compliance in 1/GPa",
        get: |e| e.machine_compliance_per_gpa,
    },
    LowerBound {
        path: "extensions.additive_rolling_resistance.wc",
        lowest: 0.0,
        what: "a rolling-resistance coefficient",
        get: |e| e.additive_rolling_resistance.wc,
    },
    LowerBound {
        path: "extensions.additive_rolling_resistance.ni",
        lowest: 0.0,
        what: "a rolling-resistance coefficient",
        get: |e| e.additive_rolling_resistance.ni,
    },
];

/// The lower bound of [`EXTENSION_LOWER_BOUNDS`] for `path`, if it has one.
pub fn extension_lower_bound(path: &str) -> Option<f64> {
    EXTENSION_LOWER_BOUNDS.iter().find(|b| b.path == path).map(|b| b.lowest)
}

/// Model extensions (all off by default; the diagnosis library switches them on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Extensions {
    /// `additive-porosity`: extra porosity per wt% of additive (porosity += c_wc wc_wt + c_ni ni_wt).
    pub additive_porosity_per_wt: PerAdditive,
    /// `weak-interface`: strength factor of bonds touching WC / Ni particles (1 = off).
    pub interface_strength_factor: PerAdditive,
    /// `additive-clustering`: mean number of additive particles per cluster (1 = independent).
    pub additive_cluster_size: f64,
    /// `machine-compliance`: reported E is apparent, 1/E_app = 1/E + c; c in 1/GPa (0 = off).
    pub machine_compliance_per_gpa: f64,
    /// `additive-rolling`: rolling-resistance coefficient mu_r of frictional contacts that touch a
    /// WC / Ni particle (angular grains interlock; 0 = off). physics::rolling.
    pub additive_rolling_resistance: PerAdditive,
    /// `matrix-friction`: relative rise of every contact's Coulomb friction per wt% of additive,
    /// mu = mu_table (1 + c_wc wc_wt + c_ni ni_wt) (0 = off).
    pub matrix_friction_per_wt: PerAdditive,
    /// The contact of a pair whose contact and parallel bonds have both broken: `Installation`
    /// (the default, every result documented before 2026-12-24) keeps the bond's reference
    /// overlap, `kn (U - U_ref)`, so a pair bonded across a gap pushes back before its disks touch;
    /// `Touching` is PFC2D's linear contact on the actual overlap for pairs bonded across a gap,
    /// `kn max(0, U - max(U_ref, 0))` (pairs bonded with overlap keep their force-free start).
    /// CPU path only. docs/LAB.md, "Differences from PFC2D 3.1".
    pub broken_pair_contact: BrokenPairContact,
}

/// The reference of a broken pair's contact ([`Extensions::broken_pair_contact`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum BrokenPairContact {
    #[default]
    Installation,
    Touching,
}

impl Extensions {
    /// Rolling-resistance coefficient by particle kind (index `Kind as usize`; Co has none).
    pub fn rolling_by_kind(&self) -> [f64; 3] {
        [0.0, self.additive_rolling_resistance.wc, self.additive_rolling_resistance.ni]
    }
    /// The extensions that act on bonded pairs (`weak-interface` strength factors, additive
    /// rolling resistance), as `state::bond_params` takes them.
    pub fn bond_scale(&self) -> crate::state::BondScale {
        crate::state::BondScale {
            wc: self.interface_strength_factor.wc,
            ni: self.interface_strength_factor.ni,
            rolling: self.rolling_by_kind(),
            touching_after_break: self.broken_pair_contact == BrokenPairContact::Touching,
        }
    }
}

impl Default for Extensions {
    fn default() -> Self {
        Extensions {
            additive_porosity_per_wt: PerAdditive::default(),
            interface_strength_factor: PerAdditive { wc: 1.0, ni: 1.0 },
            additive_cluster_size: 1.0,
            machine_compliance_per_gpa: 0.0,
            additive_rolling_resistance: PerAdditive::default(),
            matrix_friction_per_wt: PerAdditive::default(),
            broken_pair_contact: BrokenPairContact::Installation,
        }
    }
}

/// A scene: one composition with its specimen, tests and solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    pub composition: Composition,
    /// Material table, a path relative to the scene file (default: materials.ron beside it).
    #[serde(default = "default_materials")]
    pub materials: String,
    #[serde(default)]
    pub count_convention: CountConvention,
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub specimen: SpecimenSpec,
    #[serde(default)]
    pub bending: BendingSpec,
    #[serde(default)]
    pub compression: CompressionSpec,
    #[serde(default)]
    pub solver: SolverSpec,
    #[serde(default)]
    pub extensions: Extensions,
}

fn default_materials() -> String {
    "materials.ron".into()
}
fn default_seed() -> u64 {
    1
}

/// Resolution of a run: the box is kept, the mean radius is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Resolution {
    /// The paper's size (mean radius 24 um, about 88k particles in bending).
    Full,
    /// Mean radius x 3 (about 9,800 particles in bending).
    Quick,
    /// Mean radius x 6 (about 2,400 particles in bending).
    Coarse,
}

impl Resolution {
    pub fn radius_scale(self) -> f64 {
        match self {
            Resolution::Full => 1.0,
            Resolution::Quick => 3.0,
            Resolution::Coarse => 6.0,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Resolution::Full => "full",
            Resolution::Quick => "quick",
            Resolution::Coarse => "coarse",
        }
    }
}

/// A loaded scene with its resolved material table.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    pub scene: Scene,
    pub path: PathBuf,
    pub materials: Materials,
    pub table: MaterialTable,
}

/// Directory of the bundled scenes: `$GPU_DEM_SCENES`, else `./scenes`, else the crate's own.
pub fn scenes_dir() -> PathBuf {
    if let Ok(d) = std::env::var("GPU_DEM_SCENES") {
        return PathBuf::from(d);
    }
    let local = PathBuf::from("scenes");
    if local.is_dir() {
        return local;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

/// Resolves `NAME|PATH`: an existing path as given, else a bare name against the scenes
/// directory (`.ron` added when missing).
pub fn resolve_scene_path(name: &str) -> Result<PathBuf, SceneError> {
    let p = PathBuf::from(name);
    if p.is_file() {
        return Ok(p);
    }
    if p.is_dir() {
        return Err(SceneError {
            file: name.into(),
            line: None,
            field: None,
            message: "is a folder, not a scene file (give a .ron file, or a bare name from scenes/)".into(),
        });
    }
    let mut candidates = vec![p.clone(), scenes_dir().join(name)];
    if !name.ends_with(".ron") {
        candidates.push(scenes_dir().join(format!("{name}.ron")));
    }
    for c in &candidates {
        if c.is_file() {
            return Ok(c.clone());
        }
    }
    Err(SceneError {
        file: name.into(),
        line: None,
        field: None,
        message: format!(
            "no such scene (looked for {})",
            candidates.iter().map(|c| c.display().to_string()).collect::<Vec<_>>().join(", ")
        ),
    })
}

/// RON text with its comments (`// ...` to the end of the line, `/* ... */`, nested) replaced by
/// spaces, line breaks kept, so that byte offsets and line numbers stay those of the text;
/// string literals are left alone.
fn blank_ron_comments(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = b.to_vec();
    let (mut i, mut depth, mut in_str) = (0usize, 0usize, false);
    while i < b.len() {
        let two = (b[i], b.get(i + 1).copied().unwrap_or(0));
        if depth > 0 {
            if two == (b'*', b'/') {
                depth -= 1;
                out[i] = b' ';
                out[i + 1] = b' ';
                i += 2;
                continue;
            }
            if two == (b'/', b'*') {
                depth += 1;
                out[i] = b' ';
                out[i + 1] = b' ';
                i += 2;
                continue;
            }
            if b[i] != b'\n' {
                out[i] = b' ';
            }
            i += 1;
        } else if in_str {
            match b[i] {
                b'\\' => i += 2,
                b'"' => {
                    in_str = false;
                    i += 1;
                }
                _ => i += 1,
            }
        } else if two == (b'/', b'/') {
            while i < b.len() && b[i] != b'\n' {
                out[i] = b' ';
                i += 1;
            }
        } else if two == (b'/', b'*') {
            depth = 1;
            out[i] = b' ';
            out[i + 1] = b' ';
            i += 2;
        } else if b[i] == b'"' {
            in_str = true;
            i += 1;
        } else if let Some(end) = raw_string_end(b, i) {
            // r"..." / r#"..."#: no escapes inside, and a quote ends it only with its hashes
            i = end;
        } else if b[i] == b'\'' {
            // a char literal ('x', '\n', '"', a multi-byte character) is skipped whole
            i = char_literal_end(b, i);
        } else {
            i += 1;
        }
    }
    // a comment's bytes all became spaces, a multi-byte character's included, and nothing else
    // changed: the text is still UTF-8
    String::from_utf8(out).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
}

/// The byte after a char literal that starts with the quote at `i` (`'x'`, `'\\n'`, a multi-byte
/// character), or `i + 1` when no literal closes there.
fn char_literal_end(b: &[u8], i: usize) -> usize {
    let mut j = i + 1;
    if b.get(j) == Some(&b'\\') {
        j += 2;
    } else {
        j += 1;
        while j < b.len() && (b[j] & 0xC0) == 0x80 {
            j += 1;
        }
    }
    if b.get(j) == Some(&b'\'') {
        j + 1
    } else {
        i + 1
    }
}

/// Where a raw string literal starting at `i` (`r"`, `r#"`, ...) ends (the byte after its closing
/// quote and hashes), if one starts there.
fn raw_string_end(b: &[u8], i: usize) -> Option<usize> {
    if b[i] != b'r' || (i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_')) {
        return None;
    }
    let mut j = i + 1;
    while b.get(j) == Some(&b'#') {
        j += 1;
    }
    if b.get(j) != Some(&b'"') {
        return None;
    }
    let hashes = j - i - 1;
    j += 1;
    while j < b.len() {
        if b[j] == b'"' && b[j + 1..].iter().take(hashes).filter(|&&c| c == b'#').count() == hashes {
            return Some(j + 1 + hashes);
        }
        j += 1;
    }
    Some(b.len())
}

/// Line (1-based) of `field` (a dotted path) in RON text: the last segment's first key occurrence
/// after the parent's.
pub fn find_field_line(text: &str, path: &str) -> Option<usize> {
    // comments may quote field names: search the text with them blanked (lines kept)
    let blanked = blank_ron_comments(text);
    let text = blanked.as_str();
    let mut from = 0usize;
    let mut found = None;
    for seg in path.split('.') {
        let seg = seg.trim_matches('"');
        let mut pos = None;
        let mut search = from;
        while let Some(k) = text[search..].find(seg) {
            let at = search + k;
            let before_ok = at == 0 || !text[..at].chars().last().map(|c| c.is_alphanumeric() || c == '_').unwrap_or(false);
            let rest = &text[at + seg.len()..];
            let rest = rest.trim_start_matches('"');
            let after_ok = rest.trim_start().starts_with(':');
            if before_ok && after_ok {
                pos = Some(at);
                break;
            }
            search = at + seg.len();
        }
        match pos {
            Some(p) => {
                from = p;
                found = Some(p);
            }
            None => return found.map(|p| text[..p].matches('\n').count() + 1),
        }
    }
    found.map(|p| text[..p].matches('\n').count() + 1)
}

/// Parses a RON value from the command line into JSON: numbers, bools, quoted or bare strings.
fn parse_set_value(v: &str) -> serde_json::Value {
    if let Ok(j) = serde_json::from_str::<serde_json::Value>(v) {
        return j;
    }
    serde_json::Value::String(v.to_string())
}

/// Applies `path=value` overrides to a scene.
pub fn apply_overrides(scene: &Scene, sets: &[String]) -> Result<Scene, SceneError> {
    // without overrides the scene itself
    let mut out = scene.clone();
    let mut v = serde_json::to_value(scene).expect("scene serialises");
    for s in sets {
        let err = |m: String| SceneError {
            file: format!("--set {s}"),
            line: None,
            field: s.split('=').next().map(|x| x.to_string()),
            message: m,
        };
        let (path, value) = s.split_once('=').ok_or_else(|| err("expected path=value".into()))?;
        let mut cur = &mut v;
        let segs: Vec<&str> = path.split('.').collect();
        for (k, seg) in segs.iter().enumerate() {
            let obj = cur.as_object_mut().ok_or_else(|| err(format!("`{seg}` is not inside a section")))?;
            if !obj.contains_key(*seg) {
                let known: Vec<String> = obj.keys().cloned().collect();
                return Err(err(format!("unknown field `{seg}` (known: {})", known.join(", "))));
            }
            if k + 1 == segs.len() {
                obj.insert(seg.to_string(), parse_set_value(value));
                break;
            }
            cur = obj.get_mut(*seg).unwrap();
        }
        // each override is checked as it is applied, so that a value of the wrong type names its
        // `--set`; the last one's scene is the result
        out = serde_json::from_value::<Scene>(v.clone()).map_err(|e| err(format!("the value `{value}` does not fit the field: {e}")))?;
    }
    Ok(out)
}

/// The dotted path of a RON parse error's field: the keys of the sections and map entries around
/// the error's position (`pairs.Co-Co`, `specimen`), then the field itself (`field_name_of_ron_error`).
fn field_of_ron_error(text: &str, e: &ron::error::SpannedError) -> Option<String> {
    let name = field_name_of_ron_error(text, e)?;
    let mut path = enclosing_ron_keys(text, e.span.start.line, e.span.start.col);
    path.push(name);
    Some(path.join("."))
}

/// The keys that open the sections enclosing a position (1-based line and character column) of RON
/// text, outermost first: for a position inside `pairs: { "Co-Co": ( ... ) }`'s inner parentheses,
/// `["pairs", "Co-Co"]`. The innermost section's own keys are not included; sections without a key
/// (list items, the top-level value) add nothing. Comments, strings and char literals are skipped.
fn enclosing_ron_keys(text: &str, line: usize, col: usize) -> Vec<String> {
    let blanked = blank_ron_comments(text);
    let b = blanked.as_bytes();
    // byte offset of the position (the end of the text for a line 0 or past the last line)
    let start: usize = blanked.split_inclusive('\n').take(line.saturating_sub(1)).map(str::len).sum();
    let end = if line == 0 {
        b.len()
    } else {
        let rest = &blanked[start..];
        let line_len = rest.find('\n').unwrap_or(rest.len());
        start + rest[..line_len].char_indices().nth(col.saturating_sub(1)).map(|(i, _)| i).unwrap_or(line_len)
    };
    // each open section's latest key
    let mut stack: Vec<Option<String>> = Vec::new();
    let mut token: Option<String> = None;
    let mut i = 0usize;
    while i < end {
        let c = b[i];
        if c == b'"' {
            let mut j = i + 1;
            let mut s = Vec::new();
            while j < b.len() && b[j] != b'"' {
                if b[j] == b'\\' {
                    j += 1;
                }
                if j < b.len() {
                    s.push(b[j]);
                }
                j += 1;
            }
            token = Some(String::from_utf8_lossy(&s).into_owned());
            i = j + 1;
        } else if let Some(e) = raw_string_end(b, i) {
            token = None;
            i = e;
        } else if c == b'\'' {
            token = None;
            i = char_literal_end(b, i);
        } else if c.is_ascii_alphanumeric() || c == b'_' {
            let j = i + b[i..].iter().take_while(|&&c| c.is_ascii_alphanumeric() || c == b'_').count();
            token = Some(blanked[i..j].to_string());
            i = j;
        } else {
            match c {
                b':' => {
                    if let (Some(t), Some(top)) = (token.take(), stack.last_mut()) {
                        *top = Some(t);
                    }
                }
                b'(' | b'{' | b'[' => stack.push(None),
                b')' | b'}' | b']' => {
                    stack.pop();
                }
                _ if c.is_ascii_whitespace() => {
                    i += 1;
                    continue;
                }
                _ => {}
            }
            token = None;
            i += 1;
        }
    }
    stack.pop();
    stack.into_iter().flatten().collect()
}

/// The key written on a RON error's line (`key: value`), or the struct field a message names.
fn field_name_of_ron_error(text: &str, e: &ron::error::SpannedError) -> Option<String> {
    let message = e.code.to_string();
    // ron's messages quote the field they are about: "Unexpected field named `x`", "Unexpected missing field named `x`"
    const NAMED: &str = "field named `";
    if let Some(a) = message.find(NAMED).map(|a| a + NAMED.len()) {
        if let Some(b) = message[a..].find('`') {
            let name = &message[a..a + b];
            if !name.is_empty() && name.chars().all(|c| c.is_alphanumeric() || c == '_') {
                return Some(name.to_string());
            }
        }
    }
    let line = text.lines().nth(e.span.start.line.checked_sub(1)?)?;
    // RON counts the column in characters: the byte where that character starts
    let col = e.span.start.col.saturating_sub(1);
    let col = line.char_indices().nth(col).map_or(line.len(), |(i, _)| i);
    // the last `key:` before the error's column on its line
    let head = line.get(..col).unwrap_or(line);
    let colon = head.rfind(':')?;
    let key = head[..colon].trim_end().trim_end_matches('"');
    // the byte after the last character that is not part of a key (which may be several bytes long:
    // an invisible mark that RON reads as white space)
    let start = key
        .char_indices()
        .rev()
        .find(|&(_, c)| !(c.is_alphanumeric() || c == '_'))
        .map(|(i, c)| i + c.len_utf8())
        .unwrap_or(0);
    let key = &key[start..];
    (!key.is_empty() && !key.starts_with(|c: char| c.is_ascii_digit())).then(|| key.to_string())
}

impl Scene {
    /// The specimen's porosity with the `additive-porosity` extension,
    /// `porosity + c_wc wc_wt + c_ni ni_wt`.
    pub fn effective_porosity(&self) -> f64 {
        let e = &self.extensions.additive_porosity_per_wt;
        self.specimen.porosity + e.wc * self.composition.wc_wt + e.ni * self.composition.ni_wt
    }

    /// Friction factor of the `matrix-friction` extension, `1 + c_wc wc_wt + c_ni ni_wt`.
    pub fn friction_factor(&self) -> f64 {
        let e = &self.extensions.matrix_friction_per_wt;
        1.0 + e.wc * self.composition.wc_wt + e.ni * self.composition.ni_wt
    }

    /// Range checks; returns (field path, message) of the first bad value.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pos = |f: &str, v: f64| -> Result<(), (String, String)> {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((f.to_string(), format!("must be a positive number, got {v}")))
            }
        };
        let non_negative = |f: &str, what: &str, v: f64| -> Result<(), (String, String)> {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((f.to_string(), format!("{what} must be finite and >= 0, got {v}")))
            }
        };
        // a travel within a test's cap: in [0, cap), 0 meaning `zero`
        let below_cap = |f: &str, v: f64, cap_name: &str, cap: f64, unit: &str, zero: &str| -> Result<(), (String, String)> {
            if v >= 0.0 && v < cap {
                Ok(())
            } else {
                Err((f.to_string(), format!("must be in [0, {cap_name} = {cap}{unit}) (0: {zero}), got {v}")))
            }
        };
        let n = &self.name;
        if n.trim().is_empty() || n.starts_with('.') || n.chars().any(not_in_scene_names) {
            return Err((
                "name".into(),
                format!("`{n}`: a scene name names its run folders, so it must be non-empty, not start with `.`, and hold no `/`, `\\` or control characters"),
            ));
        }
        self.composition.validate().map_err(|(f, m)| (format!("composition.{f}"), m))?;
        let additives = self.composition.wc_wt + self.composition.ni_wt;
        if self.count_convention == CountConvention::Paper && additives > 100.0 * crate::material::CO_SHARE_OF_COX + 1e-6 {
            let f = if self.composition.wc_wt > 0.0 { "wc_wt" } else { "ni_wt" };
            return Err((
                format!("composition.{f}"),
                format!(
                    "WC + Ni = {additives} wt%: under the paper's count rule (additive particles = wt% / 70% of all \
                     particles) the additives can be at most 70 wt% (CoX at least 30 wt%); set count_convention: Volume \
                     for such compositions"
                ),
            ));
        }
        let s = &self.specimen;
        pos("specimen.mean_radius_m", s.mean_radius_m)?;
        if !(s.radius_ratio >= 1.0 && s.radius_ratio.is_finite()) {
            return Err(("specimen.radius_ratio".into(), format!("R_max/R_min must be >= 1, got {}", s.radius_ratio)));
        }
        if !(s.porosity > 0.0 && s.porosity < 1.0) {
            return Err(("specimen.porosity".into(), format!("must be in (0, 1), got {}", s.porosity)));
        }
        if !(s.lattice_jitter >= 0.0 && s.lattice_jitter <= 0.5) {
            return Err(("specimen.lattice_jitter".into(), format!("must be in [0, 0.5], got {}", s.lattice_jitter)));
        }
        if !(s.bond_gap_ratio >= 0.0 && s.bond_gap_ratio < 1.0) {
            return Err(("specimen.bond_gap_ratio".into(), format!("must be in [0, 1), got {}", s.bond_gap_ratio)));
        }
        pos("specimen.balance_force_ratio", s.balance_force_ratio)?;
        let b = &self.bending;
        pos("bending.length_m", b.length_m)?;
        pos("bending.height_m", b.height_m)?;
        pos("bending.span_m", b.span_m)?;
        if b.span_m >= b.length_m {
            return Err((
                "bending.span_m".into(),
                format!("span {} m must be shorter than the specimen length {} m", b.span_m, b.length_m),
            ));
        }
        pos("bending.roller_radius_m", b.roller_radius_m)?;
        non_negative("bending.roller_friction", "a friction coefficient", b.roller_friction)?;
        if let Some(f) = b.load_roller_friction {
            non_negative("bending.load_roller_friction", "a friction coefficient", f)?;
        }
        pos("bending.speed_m_s", b.speed_m_s)?;
        pos("bending.max_deflection_m", b.max_deflection_m)?;
        below_cap(
            "bending.ramp_travel_m",
            b.ramp_travel_m,
            "max_deflection_m",
            b.max_deflection_m,
            " m",
            "1% of the cap",
        )?;
        let window_ok = (b.e_fit_from_n == 0.0 && b.e_fit_to_n == 0.0) || (b.e_fit_from_n >= 0.0 && b.e_fit_to_n > b.e_fit_from_n && b.e_fit_to_n.is_finite());
        if !window_ok {
            let field = if b.e_fit_from_n >= 0.0 {
                "bending.e_fit_to_n"
            } else {
                "bending.e_fit_from_n"
            };
            return Err((
                field.into(),
                format!(
                    "the E fit window must be 0 <= e_fit_from_n < e_fit_to_n (N; both 0: the default window), got {} and {}",
                    b.e_fit_from_n, b.e_fit_to_n
                ),
            ));
        }
        if !(b.stop_force_fraction > 0.0 && b.stop_force_fraction < 1.0) {
            return Err((
                "bending.stop_force_fraction".into(),
                format!("must be in (0, 1), got {}", b.stop_force_fraction),
            ));
        }
        below_cap("bending.drop_hold_m", b.drop_hold_m, "max_deflection_m", b.max_deflection_m, " m", HOLD_ZERO)?;
        if b.sample_every == 0 {
            return Err(("bending.sample_every".into(), "must be >= 1".into()));
        }
        let c = &self.compression;
        pos("compression.width_m", c.width_m)?;
        pos("compression.height_m", c.height_m)?;
        pos("compression.speed_m_s", c.speed_m_s)?;
        if !(c.max_strain > 0.0 && c.max_strain < 1.0) {
            return Err((
                "compression.max_strain".into(),
                format!("must be in (0, 1) (at 1 the platens meet), got {}", c.max_strain),
            ));
        }
        if s.packing == Packing::Random {
            let thinnest = b.height_m.min(b.length_m).min(c.width_m).min(c.height_m);
            if let Err(m) = check_particles_across(thinnest, s.mean_radius_m, s.radius_ratio, "at full resolution") {
                return Err(("specimen.mean_radius_m".into(), m));
            }
        }
        non_negative("compression.platen_friction", "a friction coefficient", c.platen_friction)?;
        below_cap("compression.ramp_strain", c.ramp_strain, "max_strain", c.max_strain, "", "1% of the cap")?;
        if !(c.stop_force_fraction > 0.0 && c.stop_force_fraction < 1.0) {
            return Err((
                "compression.stop_force_fraction".into(),
                format!("must be in (0, 1), got {}", c.stop_force_fraction),
            ));
        }
        below_cap("compression.drop_hold_strain", c.drop_hold_strain, "max_strain", c.max_strain, "", HOLD_ZERO)?;
        if c.sample_every == 0 {
            return Err(("compression.sample_every".into(), "must be >= 1".into()));
        }
        let v = &self.solver;
        if !(v.damping >= 0.0 && v.damping < 1.0) {
            return Err(("solver.damping".into(), format!("local damping must be in [0, 1), got {}", v.damping)));
        }
        if !(v.dt_safety > 0.0 && v.dt_safety <= 1.0) {
            return Err(("solver.dt_safety".into(), format!("must be in (0, 1], got {}", v.dt_safety)));
        }
        if !(v.dt_s >= 0.0 && v.dt_s.is_finite()) {
            return Err(("solver.dt_s".into(), format!("must be finite and >= 0 (0: derived), got {}", v.dt_s)));
        }
        if !(v.max_added_mass >= 0.0 && v.max_added_mass.is_finite()) {
            return Err((
                "solver.max_added_mass".into(),
                format!("must be a fraction >= 0 (a large value such as 100 for no limit), got {}", v.max_added_mass),
            ));
        }
        pos("solver.skin_ratio", v.skin_ratio)?;
        let e = &self.extensions;
        for (f, x) in [
            ("extensions.interface_strength_factor.wc", e.interface_strength_factor.wc),
            ("extensions.interface_strength_factor.ni", e.interface_strength_factor.ni),
        ] {
            pos(f, x)?;
        }
        for b in &EXTENSION_LOWER_BOUNDS {
            let x = (b.get)(e);
            if !(x >= b.lowest && x.is_finite()) {
                return Err((b.path.into(), format!("{} must be finite and >= {}, got {x}", b.what, b.lowest)));
            }
        }
        let p = &e.additive_porosity_per_wt;
        let total = self.effective_porosity();
        if !(total < 1.0) {
            let f = if p.wc * self.composition.wc_wt >= p.ni * self.composition.ni_wt {
                "extensions.additive_porosity_per_wt.wc"
            } else {
                "extensions.additive_porosity_per_wt.ni"
            };
            return Err((
                f.into(),
                format!("the specimen's porosity with the additive porosity, porosity + c_wc wc_wt + c_ni ni_wt, must be below 1, got {total}"),
            ));
        }
        let m = &e.matrix_friction_per_wt;
        let scale = self.friction_factor();
        if !(scale > 0.0 && scale.is_finite()) {
            let f = if m.wc != 0.0 {
                "extensions.matrix_friction_per_wt.wc"
            } else {
                "extensions.matrix_friction_per_wt.ni"
            };
            return Err((
                f.into(),
                format!("the friction factor 1 + c_wc wc_wt + c_ni ni_wt must be finite and > 0, got {scale}"),
            ));
        }
        Ok(())
    }
}

/// The fewest diameters of the largest particle that a random packing's thinnest side must hold.
pub const MIN_PARTICLES_ACROSS: f64 = 3.0;

/// Checks that a side of `side_m` holds [`MIN_PARTICLES_ACROSS`] diameters of the largest particle
/// (radii uniform in [R_min, R_max] around `mean_radius_m`, R_max / R_min = `radius_ratio`); `at`
/// says at which resolution, for the message.
pub fn check_particles_across(side_m: f64, mean_radius_m: f64, radius_ratio: f64, at: &str) -> Result<(), String> {
    let r_max = 2.0 * mean_radius_m * radius_ratio / (1.0 + radius_ratio);
    let across = side_m / (2.0 * r_max);
    if across >= MIN_PARTICLES_ACROSS {
        Ok(())
    } else {
        Err(format!(
            "mean radius {mean_radius_m} m {at} is too large for the specimen: its thinnest side, {side_m} m, holds {across:.2} diameters of the largest particle (R_max {r_max:.3e} m), fewer than {MIN_PARTICLES_ACROSS}"
        ))
    }
}

/// A character a scene name may not hold: it names run folders (`/`, `\\`, control characters).
pub fn not_in_scene_names(ch: char) -> bool {
    ch == '/' || ch == '\\' || ch.is_control()
}

/// Parses scene text (for files and tests). An optional field takes its bare value
/// (`load_roller_friction: 0.3`) as well as `Some(0.3)`.
pub fn parse_scene(text: &str, file: &str) -> Result<Scene, SceneError> {
    // a byte-order mark, which RON does not read, is no part of the scene
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let options = ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
    options.from_str::<Scene>(text).map_err(|e| scene_error_of_ron(text, file, &e))
}

/// A RON parse error as a scene error. Where the text runs out inside an open bracket, RON
/// reports the end of the text ("Expected comma" after the last value), not where the bracket
/// opened: the message says so, and names no field (the last key read is not the one at fault).
fn scene_error_of_ron(text: &str, file: &str, e: &ron::error::SpannedError) -> SceneError {
    let at_end = ron_rest_is_blank(text, e.span.start.line, e.span.start.col);
    let (field, message) = match &e.code {
        ron::Error::ExpectedComma | ron::Error::Eof if at_end => (
            None,
            format!(
                "the text ends before every `(`, `[` or `{{` is closed ({}; a closing bracket is missing)",
                e.code
            ),
        ),
        ron::Error::ExpectedComma => (
            field_of_ron_error(text, e),
            "Expected comma (a `,` missing between two values, or a `)`, `]` or `}` missing before this point)".into(),
        ),
        c => (field_of_ron_error(text, e), c.to_string()),
    };
    SceneError {
        file: file.into(),
        line: Some(e.span.start.line),
        field,
        message,
    }
}

/// Whether nothing but white space and comments follows a position (1-based line and character
/// column) of RON text.
fn ron_rest_is_blank(text: &str, line: usize, col: usize) -> bool {
    let blanked = blank_ron_comments(text);
    let start: usize = blanked.split_inclusive('\n').take(line.saturating_sub(1)).map(str::len).sum();
    let Some(rest) = blanked.get(start..) else { return true };
    let line_len = rest.find('\n').unwrap_or(rest.len());
    let at = rest[..line_len].char_indices().nth(col.saturating_sub(1)).map_or(line_len, |(i, _)| i);
    rest[at..].trim().is_empty()
}

/// Loads a material table file.
pub fn load_materials(path: &Path) -> Result<(Materials, MaterialTable), SceneError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| SceneError {
        file: file.clone(),
        line: None,
        field: None,
        message: format!("cannot read: {e}"),
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text).to_string();
    let m: Materials = ron::from_str(&text).map_err(|e| scene_error_of_ron(&text, &file, &e))?;
    let t = m.table().map_err(|(f, msg)| SceneError {
        file: file.clone(),
        line: find_field_line(&text, &f),
        field: Some(f),
        message: msg,
    })?;
    Ok((m, t))
}

/// Loads a scene by name or path, applies `--set` overrides, `--materials`, validates.
pub fn load_scene(name: &str, sets: &[String], materials_override: Option<&Path>) -> Result<LoadedScene, SceneError> {
    let path = resolve_scene_path(name)?;
    let file = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|e| SceneError {
        file: file.clone(),
        line: None,
        field: None,
        message: format!("cannot read: {e}"),
    })?;
    let scene = parse_scene(&text, &file)?;
    if let Err((f, m)) = scene.validate() {
        return Err(SceneError {
            file,
            line: find_field_line(&text, &f),
            field: Some(f),
            message: m,
        });
    }
    let scene = apply_overrides(&scene, sets)?;
    if let Err((f, m)) = scene.validate() {
        return Err(SceneError {
            file: format!("{file} (after --set)"),
            line: None,
            field: Some(f),
            message: m,
        });
    }
    let mpath = match materials_override {
        Some(p) => p.to_path_buf(),
        None => path.parent().unwrap_or(Path::new(".")).join(&scene.materials),
    };
    if materials_override.is_none() && !mpath.is_file() {
        // the scene names a table that is not there: say which scene, line and field named it
        let set = sets.iter().any(|s| s.split('=').next() == Some("materials"));
        return Err(SceneError {
            file: if set { format!("{file} (after --set)") } else { file },
            line: if set { None } else { find_field_line(&text, "materials") },
            field: Some("materials".into()),
            message: format!(
                "no material table at {} (a path relative to the scene's folder; the default is materials.ron beside the scene)",
                mpath.display()
            ),
        });
    }
    let (materials, table) = load_materials(&mpath)?;
    Ok(LoadedScene { scene, path, materials, table })
}
