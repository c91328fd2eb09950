//! The evaluation layer: simulated TRS / UCS / E of compositions at a parameter point, averaged
//! over specimen seeds, run in parallel.
//!
//! * Specimens are built once per (geometry, composition, test, seed) with the *reference*
//!   materials of the evaluator and cached; a parameter point only re-assigns particle properties
//!   (`Particles::set_kind`) and bond parameters (`state::bond_params`) on that geometry. Every
//!   point therefore sees the same specimens (common random numbers), and genesis is paid once.
//!   Scene overrides that change the geometry (`specimen.*`, `bending.length_m`, ...,
//!   `extensions.additive_*`) are part of the cache key, so they are free parameters too.
//! * Results are cached by the inputs that can change them (the material entries of the kinds
//!   present in the composition, the overrides, composition, test, seed), so re-evaluating a
//!   composition whose materials did not change costs nothing. The load-train compliance
//!   (`extensions.machine_compliance_per_gpa`) changes no run, only the modulus read from it, so
//!   it is applied to the cached value and is not part of the key.
//! * Jobs (point x composition x test x seed) run on a rayon pool, each on a single-threaded
//!   `CpuSolver`; or, with `EvalSettings::on_gpu`, as GPU ensembles: all uncached jobs of an
//!   evaluation of one test advance together in the same dispatches.

use super::params::ParamSet;
use crate::lab::job::{self, Test};
use crate::material::{Composition, Kind, Materials, PairMaterial, PAIR_NAMES};
use crate::measured::Property;
use crate::scene::{apply_overrides, LoadedScene, Resolution, Scene};
use crate::solver::cpu::CpuSolver;
use crate::solver::gpu::GpuContext;
use crate::specimen::{self, Specimen};
use crate::state::{bond_params, BondStrengths, StrengthUse, System};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// Which test gives a property by default: TRS from bending; UCS and E from compression (see
/// docs/CALIBRATION.md, "Property mapping"). [`EvalSettings::test_of`] is the mapping an
/// evaluation uses (`--e-from bending` takes E from the beams).
pub fn test_of(p: Property) -> Test {
    match p {
        Property::Trs => Test::Bending,
        Property::Ucs | Property::E => Test::Compression,
    }
}

/// The density scaling rule before 2026-12-21 (no limit on the mass it adds): a `--set` value.
pub const UNLIMITED_DENSITY_SCALING: &str = "solver.max_added_mass=100";

/// `--set` overrides of the small test configuration (tests, the identifiability study): 12 x 3 mm
/// beams (span 10 mm, rollers 0.5 mm), 3 x 3 mm blocks, loading at 0.4 m/s. Run at the coarse
/// resolution they hold about 500 and 130 particles. They keep density scaling to the median
/// particle's step without a limit on the mass it adds (`solver.max_added_mass=100`, the rule before
/// 2026-12-21): a fast configuration that the tests and the study compare with itself, at a half to
/// a third of the steps the scenes' default limit would take in the WC compositions.
pub const SMALL_SPECIMEN_SETS: [&str; 9] = [
    "bending.length_m=0.012",
    "bending.height_m=0.003",
    "bending.span_m=0.010",
    "bending.roller_radius_m=0.0005",
    "bending.speed_m_s=0.4",
    "compression.width_m=0.003",
    "compression.height_m=0.003",
    "compression.speed_m_s=0.4",
    UNLIMITED_DENSITY_SCALING,
];

/// [`SMALL_SPECIMEN_SETS`] as owned strings.
pub fn small_specimen_sets() -> Vec<String> {
    SMALL_SPECIMEN_SETS.iter().map(|s| s.to_string()).collect()
}

/// Settings of an evaluator.
#[derive(Debug, Clone, Serialize)]
pub struct EvalSettings {
    pub resolution: Resolution,
    /// Specimen seeds; every point uses all of them (common random numbers).
    pub seeds: Vec<u64>,
    /// Seeds of the compression specimens where they differ from `seeds` (empty: `seeds`). A
    /// coarse block costs about a seventh of a coarse beam and scatters more in strength (UCS
    /// 8-17% against TRS 3-6%), so more blocks than beams buy the same precision cheaply.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub compression_seeds: Vec<u64>,
    /// Each composition on specimens of its own: seed s of composition c becomes
    /// [`composition_seed`]`(s, c)`, so that the packing error of the simulated values is
    /// independent across compositions, as a laboratory's specimens are. Off (the default), one
    /// set of seeds serves every composition: genesis packs first and assigns the kinds after,
    /// so the compositions share their packings (common random numbers across compositions too)
    /// and their seed errors are correlated. Every parameter point uses the same specimens in
    /// both cases.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub per_composition_seeds: bool,
    /// E from the bending beams (the formula modulus of the force-deflection slope, the way a
    /// laboratory's three-point bending test measures it, as the reference study's E_c was)
    /// instead of the compression blocks' secant modulus (the default).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub e_from_bending: bool,
    /// Worker threads (jobs in parallel).
    pub threads: usize,
    /// What runs the simulations: "cpu" (a single-threaded `CpuSolver` per job on `threads`
    /// workers) or the GPU adapter's name with the ensemble size.
    pub backend: String,
    /// GPU ensembles, when the simulations run there.
    #[serde(skip)]
    pub gpu: Option<GpuEval>,
}

/// Simulations on the GPU: the uncached jobs of one evaluation, grouped by test, run as
/// ensembles of at most `max_members` specimens advancing in the same dispatches.
#[derive(Clone)]
pub struct GpuEval {
    pub ctx: Arc<GpuContext>,
    pub max_members: usize,
}

impl std::fmt::Debug for GpuEval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuEval({}, {} members)", self.ctx.describe(), self.max_members)
    }
}

impl EvalSettings {
    /// Settings with the same seeds for both tests.
    pub fn new(resolution: Resolution, seeds: Vec<u64>, threads: usize) -> EvalSettings {
        EvalSettings {
            resolution,
            seeds,
            compression_seeds: Vec::new(),
            per_composition_seeds: false,
            e_from_bending: false,
            threads,
            backend: "cpu".into(),
            gpu: None,
        }
    }
    /// The same settings with the simulations on GPU ensembles of at most `max_members`.
    pub fn on_gpu(mut self, ctx: Arc<GpuContext>, max_members: usize) -> EvalSettings {
        let max_members = max_members.max(1);
        self.backend = format!("{} (ensembles of up to {max_members})", ctx.describe());
        self.gpu = Some(GpuEval { ctx, max_members });
        self
    }
    /// "cpu, 2 threads" or the GPU adapter with the ensemble size.
    pub fn runs_on(&self) -> String {
        match &self.gpu {
            Some(_) => self.backend.clone(),
            None => format!("{}, {} threads", self.backend, self.threads),
        }
    }
    /// The seeds of `test`'s specimens.
    pub fn seeds_of(&self, test: Test) -> &[u64] {
        match test {
            Test::Compression if !self.compression_seeds.is_empty() => &self.compression_seeds,
            _ => &self.seeds,
        }
    }
    /// "seeds [1, 2, 3]" or "bending seeds [1, 2, 3], compression seeds [1, ..., 8]", with
    /// ", per composition" when each composition has specimens of its own.
    pub fn seeds_text(&self) -> String {
        let t = if self.compression_seeds.is_empty() || self.compression_seeds == self.seeds {
            format!("seeds {:?}", self.seeds)
        } else {
            format!("bending seeds {:?}, compression seeds {:?}", self.seeds, self.compression_seeds)
        };
        if self.per_composition_seeds {
            t + ", per composition"
        } else {
            t
        }
    }
    /// The specimen seeds of `test` for composition `c`: [`EvalSettings::seeds_of`], mapped by
    /// [`composition_seed`] when [`EvalSettings::per_composition_seeds`] is on.
    pub fn specimen_seeds(&self, test: Test, c: &Composition) -> Vec<u64> {
        let s = self.seeds_of(test);
        if self.per_composition_seeds {
            s.iter().map(|&x| composition_seed(x, c)).collect()
        } else {
            s.to_vec()
        }
    }
    /// The seeds of the specimens that give `p`.
    pub fn seeds_of_property(&self, p: Property) -> &[u64] {
        self.seeds_of(self.test_of(p))
    }
    /// The test that gives property `p` under these settings.
    pub fn test_of(&self, p: Property) -> Test {
        match p {
            Property::E if self.e_from_bending => Test::Bending,
            _ => test_of(p),
        }
    }
    /// Where E comes from, in words.
    pub fn e_source(&self) -> &'static str {
        if self.e_from_bending {
            "the bending beams' formula modulus, L^3 m / (4 b h^3)"
        } else {
            "the compression modulus (secant at 50% of the peak)"
        }
    }
}

/// SplitMix64's finaliser: a bijection of u64 that mixes every input bit into every output bit.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The specimen seed of seed `seed` for composition `c` (with
/// [`EvalSettings::per_composition_seeds`]): a hash of the seed and the composition's wt% (to
/// 1e-6 wt%), so that it depends on the composition alone, not on its place in a file, and two
/// compositions or two seeds get unrelated packings.
pub fn composition_seed(seed: u64, c: &Composition) -> u64 {
    let q = |w: f64| (w * 1e6).round() as i64 as u64;
    let mut h = mix64(seed);
    for w in [c.cox_wt, c.wc_wt, c.ni_wt] {
        h = mix64(h ^ q(w));
    }
    h
}

/// A composition to evaluate and the properties wanted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Case {
    pub name: String,
    pub composition: Composition,
    pub properties: Vec<Property>,
}

pub use crate::lab::measure::PropStats;

/// Result of one case at one point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseResult {
    pub name: String,
    pub composition: Composition,
    pub properties: BTreeMap<Property, PropStats>,
    /// Set when a job failed (the point is then unusable).
    pub error: Option<String>,
}

/// Output of one job: strength (MPa) and E (GPa) of a test.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JobValues {
    strength_mpa: f64,
    e_gpa: f64,
}

/// A finished run kept for reuse: its strengths, how close it came to them, its values.
#[derive(Debug, Clone, Copy)]
struct StrengthRun {
    strengths: BondStrengths,
    used: StrengthUse,
    values: JobValues,
}

/// Which runs of an [`Evaluator`] note their strength use ([`Evaluator::set_strength_noting`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StrengthNoting {
    /// None: every record comes from the run's break events.
    Off,
    /// The runs of batches of one point (a fit's start points and steps), the default.
    Centres,
    /// Every run.
    Always,
}

type SpecimenCell = Arc<OnceLock<Result<Arc<Specimen>, String>>>;
type ResultCell = Arc<OnceLock<Result<JobValues, String>>>;
/// Uncached jobs of one test and sampling interval: scene, test, seed and the cell to fill.
type GpuGroup<'a> = Vec<(&'a LoadedScene, Test, u64, ResultCell)>;

/// Runs simulations for the calibration.
pub struct Evaluator {
    /// Base scene (fixed `--set` overrides applied); its composition is replaced per case.
    pub base: LoadedScene,
    /// Materials used to build the cached specimens (the calibration's start).
    pub reference: Materials,
    pub settings: EvalSettings,
    pool: rayon::ThreadPool,
    specimens: Mutex<HashMap<String, SpecimenCell>>,
    results: Mutex<HashMap<String, ResultCell>>,
    /// Finished runs of earlier batches by [`Evaluator::strength_key`], and those of the running
    /// batch (with their place in it), which join them when the batch ends.
    strength_runs: Mutex<HashMap<String, Vec<StrengthRun>>>,
    strength_pending: Mutex<Vec<(usize, String, StrengthRun)>>,
    /// Whether jobs reuse earlier runs ([`Evaluator::set_strength_reuse`]), and which runs note
    /// their loads for it ([`Evaluator::set_strength_noting`]).
    strength_reuse: bool,
    strength_noting: StrengthNoting,
    sims: AtomicUsize,
    reused: AtomicUsize,
    sim_seconds: Mutex<f64>,
}

/// Kinds present in a composition.
fn kinds_of(c: &Composition) -> Vec<Kind> {
    let mut k = vec![Kind::Co];
    if c.wc_wt > 0.0 {
        k.push(Kind::WC);
    }
    if c.ni_wt > 0.0 {
        k.push(Kind::Ni);
    }
    k
}

/// The material entries that can matter for a composition, as JSON.
fn relevant_materials(m: &Materials, c: &Composition) -> serde_json::Value {
    let kinds = kinds_of(c);
    let mut parts = serde_json::Map::new();
    for k in &kinds {
        parts.insert(k.name().into(), serde_json::to_value(m.particles.get(k.name())).unwrap());
    }
    let mut pairs = serde_json::Map::new();
    for (idx, name) in PAIR_NAMES.iter().enumerate() {
        let (a, b) = name.split_once('-').unwrap();
        let (a, b) = (Kind::parse(a).unwrap(), Kind::parse(b).unwrap());
        if kinds.contains(&a) && kinds.contains(&b) {
            let p = m.find_pair(a, b);
            pairs.insert(PAIR_NAMES[idx].into(), serde_json::to_value(p).unwrap());
        }
    }
    serde_json::json!({"particles": parts, "pairs": pairs, "kappa": m.contact_stiffness_ratio, "kappa_bar": m.parallel_bond_stiffness_ratio, "lambda": m.parallel_bond_radius_multiplier})
}

/// Re-applies the material table and the interface extension of a scene to a built specimen.
pub fn apply_materials(sys: &mut System, ls: &LoadedScene) {
    let t = &ls.table;
    for i in 0..sys.particles.len() {
        let k = Kind::from_index(sys.particles.kind[i]);
        sys.particles.set_kind(i, k, t);
    }
    specimen::apply_friction(&mut sys.particles, ls);
    let scale = ls.scene.extensions.bond_scale();
    let p = &sys.particles;
    for (b, bp) in sys.bonds.iter().zip(sys.bond_params.iter_mut()) {
        *bp = bond_params(p, b.i as usize, b.j as usize, t, &scale);
    }
    sys.settings.kappa = t.kappa;
    sys.settings.damping = ls.scene.solver.damping;
    sys.settings.rolling_mu = ls.scene.extensions.rolling_by_kind();
}

impl Evaluator {
    /// A new evaluator on `settings.threads` worker threads.
    pub fn new(base: LoadedScene, reference: Materials, settings: EvalSettings) -> anyhow::Result<Evaluator> {
        anyhow::ensure!(!settings.seeds.is_empty(), "at least one seed is needed");
        let pool = rayon::ThreadPoolBuilder::new().num_threads(settings.threads.max(1)).build()?;
        Ok(Evaluator {
            base,
            reference,
            settings,
            pool,
            specimens: Mutex::new(HashMap::new()),
            results: Mutex::new(HashMap::new()),
            strength_runs: Mutex::new(HashMap::new()),
            strength_pending: Mutex::new(Vec::new()),
            strength_reuse: true,
            strength_noting: StrengthNoting::Centres,
            sims: AtomicUsize::new(0),
            reused: AtomicUsize::new(0),
            sim_seconds: Mutex::new(0.0),
        })
    }

    /// Simulations run so far (cache hits not counted).
    pub fn simulations(&self) -> usize {
        self.sims.load(Ordering::Relaxed)
    }
    /// Turns the reuse of runs across strengths ([`Evaluator::reusable`]) on (the default) or off.
    /// An evaluator whose points never differ from each other in strengths alone (the fine
    /// checks of a multi-fidelity calibration, a validation at one point) has nothing to reuse.
    /// The values are the same either way.
    pub fn set_strength_reuse(&mut self, on: bool) {
        self.strength_reuse = on;
    }

    /// Which runs note the largest load over strength of their tests
    /// (`CpuSolver::track_strength_use`), so that a run also answers jobs with weaker bonds than
    /// its own, as long as they stay above the loads it reached; the record of a run that does
    /// not note comes from its break events alone (`StrengthUse::from_breaks`) and answers only
    /// jobs with stronger bonds where it broke none. Noting costs one-thread coarse bending
    /// 13-17% of its time (docs/BENCHMARKS.md), so by default ([`StrengthNoting::Centres`]) only
    /// the runs of one-point batches note: the start points and steps of a fit, around which
    /// its finite-difference batches then vary one parameter at a time.
    pub fn set_strength_noting(&mut self, noting: StrengthNoting) {
        self.strength_noting = noting;
    }

    /// Jobs answered by an earlier run that differed from them only in strengths it never came
    /// near ([`Evaluator::evaluate_each`]); not counted in [`Evaluator::simulations`].
    pub fn reused_runs(&self) -> usize {
        self.reused.load(Ordering::Relaxed)
    }
    /// Sum of the wall time of all simulations (genesis included), s.
    pub fn simulated_seconds(&self) -> f64 {
        *self.sim_seconds.lock().unwrap()
    }

    /// The scene of a case at a point (composition replaced, overrides applied, materials set).
    pub fn scene_for(&self, ps: &ParamSet, case_name: &str, c: &Composition) -> Result<LoadedScene, String> {
        let mut scene = self.base.scene.clone();
        scene.composition = *c;
        // a data file's composition name may hold characters a scene name may not (`/`)
        scene.name = case_name
            .trim_start_matches('.')
            .chars()
            .map(|ch| if crate::scene::not_in_scene_names(ch) { '_' } else { ch })
            .collect();
        if scene.name.trim().is_empty() {
            scene.name = "composition".into();
        }
        let scene = apply_overrides(&scene, &ps.override_strings()).map_err(|e| e.to_string())?;
        scene.validate().map_err(|(f, m)| format!("scene of {case_name}: field `{f}`: {m}"))?;
        let table = ps.materials.table().map_err(|(f, m)| format!("materials: field `{f}`: {m}"))?;
        Ok(LoadedScene {
            scene,
            path: self.base.path.clone(),
            materials: ps.materials.clone(),
            table,
        })
    }

    fn geometry_key(ls: &LoadedScene, test: Test, res: Resolution, seed: u64) -> String {
        let s = &ls.scene;
        let dims = match test {
            Test::Bending => serde_json::json!([s.bending.length_m, s.bending.height_m]),
            Test::Compression => serde_json::json!([s.compression.width_m, s.compression.height_m]),
        };
        serde_json::json!({
            "specimen": s.specimen, "composition": s.composition, "count": s.count_convention, "dims": dims,
            "porosity_ext": s.extensions.additive_porosity_per_wt, "cluster": s.extensions.additive_cluster_size,
            "test": test.name(), "res": res.name(), "seed": seed,
        })
        .to_string()
    }

    fn specimen(&self, ls: &LoadedScene, test: Test, seed: u64) -> Result<Arc<Specimen>, String> {
        let key = Self::geometry_key(ls, test, self.settings.resolution, seed);
        let cell = self.specimens.lock().unwrap().entry(key).or_default().clone();
        cell.get_or_init(|| {
            let mut gls = ls.clone();
            gls.materials = self.reference.clone();
            gls.table = self.reference.table().map_err(|(f, m)| format!("reference materials: `{f}`: {m}"))?;
            specimen::build(&gls, test.shape(), self.settings.resolution, seed)
                .map(Arc::new)
                .map_err(|e| e.to_string())
        })
        .clone()
    }

    /// The scene a job simulates: the point's, without load-train compliance. The compliance
    /// changes no simulation, only the modulus read from it (`measure::apparent_modulus_gpa`),
    /// which [`Evaluator::evaluate_each`] applies to the cached value, so points that differ in it
    /// alone share their runs.
    fn run_scene(scene: &Scene) -> Scene {
        let mut s = scene.clone();
        s.extensions.machine_compliance_per_gpa = 0.0;
        s
    }

    /// The result cell of a job, keyed by its [`Evaluator::run_scene`].
    fn result_cell(&self, ls: &LoadedScene, test: Test, seed: u64) -> ResultCell {
        let key = serde_json::json!({
            "materials": relevant_materials(&ls.materials, &ls.scene.composition),
            "scene": Self::run_scene(&ls.scene), "test": test.name(), "res": self.settings.resolution.name(), "seed": seed,
        })
        .to_string();
        self.results.lock().unwrap().entry(key).or_default().clone()
    }

    /// A job's specimen with the point's materials, walls and loading, for its
    /// [`Evaluator::run_scene`] (the modulus is the specimen's own).
    fn prepared(&self, ls: &LoadedScene, test: Test, seed: u64) -> Result<job::PreparedJob, String> {
        let sp = self.specimen(ls, test, seed)?;
        let mut sys = sp.system.clone();
        apply_materials(&mut sys, ls);
        let raw = LoadedScene {
            scene: Self::run_scene(&ls.scene),
            ..ls.clone()
        };
        let mut j =
            job::prepare(&raw, test, sys, sp.stats.clone(), true, 0.0).map_err(|e| format!("{} of {} (seed {seed}): {e}", test.name(), ls.scene.name))?;
        // the values come from the curve alone
        j.loading.snapshots = false;
        Ok(j)
    }

    fn values_of(ls: &LoadedScene, test: Test, seed: u64, out: Result<job::JobOutput, job::JobError>) -> Result<JobValues, String> {
        let out = out.map_err(|e| format!("{} of {} (seed {seed}): {e}", test.name(), ls.scene.name))?;
        if out.run.no_failure_within_cap {
            // the largest force reached is a lower bound of the strength: no value for a fit
            return Err(format!(
                "{} of {} (seed {seed}): no failure within the travel cap ({}), so its strength would be a lower bound; raise the cap with --set",
                test.name(),
                ls.scene.name,
                test.travel_cap(&ls.scene)
            ));
        }
        let v = JobValues {
            strength_mpa: out.measured.strength_mpa(),
            e_gpa: out.measured.e_gpa(),
        };
        if !(v.strength_mpa.is_finite() && v.strength_mpa > 0.0) {
            return Err(format!("{} of {} (seed {seed}): no finite strength", test.name(), ls.scene.name));
        }
        Ok(v)
    }

    /// A job's key without its bond strengths (the material table's strength fields and the
    /// `weak-interface` factors left out) and those strengths: two jobs with the same key differ
    /// at most in what only the bonds' strength tests read.
    fn strength_key(&self, ls: &LoadedScene, test: Test, seed: u64) -> (String, BondStrengths) {
        let c = &ls.scene.composition;
        let mut materials = relevant_materials(&ls.materials, c);
        if let Some(pairs) = materials.get_mut("pairs").and_then(|v| v.as_object_mut()) {
            for v in pairs.values_mut() {
                if let Some(o) = v.as_object_mut() {
                    // the fields that only the strength tests read
                    for f in PairMaterial::STRENGTH_FIELDS {
                        o.remove(f);
                    }
                }
            }
        }
        let mut scene = Self::run_scene(&ls.scene);
        scene.extensions.interface_strength_factor = crate::scene::PerAdditive { wc: 1.0, ni: 1.0 };
        let key = serde_json::json!({
            "materials": materials, "scene": scene, "test": test.name(), "res": self.settings.resolution.name(), "seed": seed,
        })
        .to_string();
        let scale = ls.scene.extensions.bond_scale();
        let kinds = kinds_of(c);
        let mut st = BondStrengths {
            pa: [[0.0; 4]; 6],
            factor: [1.0; 6],
        };
        for &a in &kinds {
            for &b in &kinds {
                if let Some(p) = ls.materials.find_pair(a, b) {
                    let idx = crate::material::pair_index(a, b);
                    st.pa[idx] = p.strengths_pa();
                    st.factor[idx] = scale.strength_factor(a, b);
                }
            }
        }
        (key, st)
    }

    /// The values of an earlier batch's run that answers a job with `key` and `strengths`: the
    /// same job but for strengths that the run never came near ([`StrengthUse::admits`]), so
    /// that the job would repeat it bit for bit.
    fn reusable(&self, key: &str, strengths: &BondStrengths) -> Option<JobValues> {
        let runs = self.strength_runs.lock().unwrap();
        runs.get(key)?.iter().find(|r| r.used.admits(&r.strengths, strengths)).map(|r| r.values)
    }

    /// The job's values from its result cell ([`Evaluator::result_cell`]): cached, or answered by
    /// an earlier batch's run ([`Evaluator::reusable`]), or simulated on a one-thread solver, its
    /// strength use kept for later batches (`order` is the job's place in its batch; `note`:
    /// the run notes its loads, else its record comes from its break events).
    fn run_one(&self, cell: &ResultCell, ls: &LoadedScene, test: Test, seed: u64, order: usize, note: bool) -> Result<JobValues, String> {
        cell.get_or_init(|| {
            let reuse = self.strength_reuse.then(|| self.strength_key(ls, test, seed));
            if let Some((key, strengths)) = &reuse {
                if let Some(v) = self.reusable(key, strengths) {
                    self.reused.fetch_add(1, Ordering::Relaxed);
                    return Ok(v);
                }
            }
            let track = reuse.is_some() && note;
            let t0 = std::time::Instant::now();
            let factory = move |sys: System| -> Result<Box<dyn crate::solver::Solver>, crate::solver::SolverError> {
                let mut s = CpuSolver::with_threads(sys, Some(1));
                if track {
                    s.track_strength_use();
                }
                Ok(Box::new(s))
            };
            let out = self.prepared(ls, test, seed).and_then(|j| {
                let o = j.run(&factory);
                let used = o
                    .as_ref()
                    .ok()
                    .map(|o| o.strength_use.unwrap_or_else(|| StrengthUse::from_breaks(&o.run.events)));
                Self::values_of(ls, test, seed, o).map(|v| (v, used))
            });
            self.sims.fetch_add(1, Ordering::Relaxed);
            *self.sim_seconds.lock().unwrap() += t0.elapsed().as_secs_f64();
            if let (Ok((values, Some(used))), Some((key, strengths))) = (&out, reuse) {
                let run = StrengthRun {
                    strengths,
                    used: *used,
                    values: *values,
                };
                self.strength_pending.lock().unwrap().push((order, key, run));
            }
            out.map(|(v, _)| v)
        })
        .clone()
    }

    /// Makes the runs of the batch that ended available to later batches, in the batch's order
    /// (a job finds the first run that answers it; the order of a batch's parallel runs is not
    /// fixed, their place in it is).
    fn commit_strength_runs(&self) {
        let mut pending = std::mem::take(&mut *self.strength_pending.lock().unwrap());
        pending.sort_by_key(|p| p.0);
        let mut runs = self.strength_runs.lock().unwrap();
        for (_, key, run) in pending {
            runs.entry(key).or_default().push(run);
        }
    }

    /// Runs the jobs whose results are not cached on GPU ensembles and caches them: one ensemble
    /// per test and sampling interval, split into ensembles of at most `max_members`. A member
    /// that failed (its own blow-up or overflow, which freezes it alone, or a device error of the
    /// whole ensemble) is re-run alone, so each job gets the error text it would get alone (a
    /// member advances bit for bit as its solo run); the other members' results stand.
    fn run_on_gpu(&self, g: &GpuEval, jobs: &[(&LoadedScene, Test, u64)]) {
        let mut groups: BTreeMap<(u8, u64), GpuGroup> = BTreeMap::new();
        let mut seen = std::collections::HashSet::new();
        for &(ls, t, s) in jobs {
            let cell = self.result_cell(ls, t, s);
            if cell.get().is_some() || !seen.insert(Arc::as_ptr(&cell) as usize) {
                continue;
            }
            let every = match t {
                Test::Bending => ls.scene.bending.sample_every,
                Test::Compression => ls.scene.compression.sample_every,
            };
            groups
                .entry((if t == Test::Bending { 0 } else { 1 }, every))
                .or_default()
                .push((ls, t, s, cell));
        }
        for group in groups.values() {
            for chunk in group.chunks(g.max_members) {
                let t0 = std::time::Instant::now();
                let mut prepared = Vec::new();
                let mut members = Vec::new();
                for (k, &(ls, t, s, ref cell)) in chunk.iter().enumerate() {
                    match self.prepared(ls, t, s) {
                        Ok(j) => {
                            prepared.push(j);
                            members.push(k);
                        }
                        Err(e) => {
                            let _ = cell.set(Err(e));
                        }
                    }
                }
                let n = prepared.len();
                let outs: Vec<Result<job::JobOutput, job::JobError>> = match job::run_prepared_ensemble(g.ctx.clone(), prepared) {
                    Ok(v) => v,
                    Err(e) => (0..n)
                        .map(|_| Err(job::JobError::Solver(crate::solver::SolverError::Gpu(e.to_string()))))
                        .collect(),
                };
                for (k, out) in members.into_iter().zip(outs) {
                    let (ls, t, s, cell) = &chunk[k];
                    let out = match out {
                        Err(_) if n > 1 => {
                            self.sims.fetch_add(1, Ordering::Relaxed);
                            match self.prepared(ls, *t, *s) {
                                Ok(j) => j.run(job::gpu_factory(g.ctx.clone()).as_ref()),
                                Err(e) => {
                                    let _ = cell.set(Err(e));
                                    continue;
                                }
                            }
                        }
                        o => o,
                    };
                    let _ = cell.set(Self::values_of(ls, *t, *s, out));
                }
                self.sims.fetch_add(n, Ordering::Relaxed);
                *self.sim_seconds.lock().unwrap() += t0.elapsed().as_secs_f64();
            }
        }
    }

    /// Evaluates every case at every point; `out[point][case]`.
    pub fn evaluate(&self, points: &[ParamSet], cases: &[Case]) -> Vec<Vec<CaseResult>> {
        let items: Vec<(&ParamSet, &[Case])> = points.iter().map(|p| (p, cases)).collect();
        self.evaluate_each(&items)
    }

    /// Evaluates each point at its own cases, all in one parallel batch (one tail for the whole
    /// batch instead of one per call); `out[item][case]`. A job that another item of the batch
    /// shares (same result key) runs once.
    pub fn evaluate_each(&self, items: &[(&ParamSet, &[Case])]) -> Vec<Vec<CaseResult>> {
        // scenes per (point, case)
        let scenes: Vec<Vec<Result<LoadedScene, String>>> = items
            .iter()
            .map(|(ps, cases)| cases.iter().map(|c| self.scene_for(ps, &c.name, &c.composition)).collect())
            .collect();
        let mut jobs: Vec<(usize, usize, Test, u64)> = Vec::new();
        for (pi, (_, cases)) in items.iter().enumerate() {
            for (ci, c) in cases.iter().enumerate() {
                let tests: Vec<Test> = [Test::Bending, Test::Compression]
                    .into_iter()
                    .filter(|t| c.properties.iter().any(|p| self.settings.test_of(*p) == *t))
                    .collect();
                for t in tests {
                    for s in self.settings.specimen_seeds(t, &c.composition) {
                        jobs.push((pi, ci, t, s));
                    }
                }
            }
        }
        // bending (the long jobs) first, so that the short ones fill the cores at the end
        jobs.sort_by_key(|j| if j.2 == Test::Bending { 0 } else { 1 });
        // Build the specimens before the parallel section. Genesis runs parallel work itself; done
        // inside a job's OnceLock, a waiting worker could steal another job of this batch that needs
        // the same, still unbuilt specimen, and wait on itself forever.
        for &(pi, ci, t, s) in &jobs {
            if let Ok(ls) = &scenes[pi][ci] {
                let _ = self.specimen(ls, t, s);
            }
        }
        if let Some(g) = &self.settings.gpu {
            let todo: Vec<(&LoadedScene, Test, u64)> = jobs
                .iter()
                .filter_map(|&(pi, ci, t, s)| scenes[pi][ci].as_ref().ok().map(|ls| (ls, t, s)))
                .collect();
            self.run_on_gpu(g, &todo);
        }
        // one run per result key: two workers on the same key would leave one waiting on the other.
        // `unique`: the job that runs and its scene with its result cell; `slot[k]`: job k's run
        type Run<'a> = (usize, Result<(&'a LoadedScene, ResultCell), String>);
        let mut slot_of_cell: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
        let mut unique: Vec<Run> = Vec::new();
        let slot: Vec<usize> = jobs
            .iter()
            .enumerate()
            .map(|(k, &(pi, ci, t, s))| {
                let run = scenes[pi][ci].as_ref().map(|ls| (ls, self.result_cell(ls, t, s))).map_err(Clone::clone);
                let fresh = unique.len();
                let u = match &run {
                    Ok((_, cell)) => *slot_of_cell.entry(Arc::as_ptr(cell) as usize).or_insert(fresh),
                    Err(_) => fresh,
                };
                if u == fresh {
                    unique.push((k, run));
                }
                u
            })
            .collect();
        let note = match self.strength_noting {
            StrengthNoting::Off => false,
            StrengthNoting::Centres => items.len() == 1,
            StrengthNoting::Always => true,
        };
        // the workers take the jobs in their order (the long ones first)
        let workers = self.pool.current_num_threads();
        let ran: Vec<Result<JobValues, String>> = self.pool.install(|| {
            job::run_in_order(unique.len(), workers, |u| {
                let (k, run) = &unique[u];
                let (_, _, t, s) = jobs[*k];
                match run {
                    Ok((ls, cell)) => self.run_one(cell, ls, t, s, *k, note),
                    Err(e) => Err(e.clone()),
                }
            })
        });
        // a job of this batch reuses runs of earlier batches only, so what runs does not depend
        // on the order in which the batch's parallel jobs finish
        self.commit_strength_runs();
        let results: Vec<&Result<JobValues, String>> = slot.iter().map(|&u| &ran[u]).collect();
        let mut out = Vec::new();
        for (pi, (_, cases)) in items.iter().enumerate() {
            let mut row = Vec::new();
            for (ci, c) in cases.iter().enumerate() {
                let mut error = None;
                let mut props = BTreeMap::new();
                let compliance = scenes[pi][ci].as_ref().map_or(0.0, |ls| ls.scene.extensions.machine_compliance_per_gpa);
                for p in &c.properties {
                    let t = self.settings.test_of(*p);
                    let mut vals = Vec::new();
                    for (k, j) in jobs.iter().enumerate() {
                        if j.0 == pi && j.1 == ci && j.2 == t {
                            match results[k] {
                                Ok(v) => vals.push(match p {
                                    Property::Trs | Property::Ucs => v.strength_mpa,
                                    Property::E => crate::lab::measure::apparent_modulus_gpa(v.e_gpa, compliance),
                                }),
                                Err(e) => error = Some(e.clone()),
                            }
                        }
                    }
                    if !vals.is_empty() {
                        props.insert(*p, PropStats::from_values(vals));
                    }
                }
                row.push(CaseResult {
                    name: c.name.clone(),
                    composition: c.composition,
                    properties: props,
                    error,
                });
            }
            out.push(row);
        }
        out
    }
}
