//! Calibration parameters: named handles on the material table (and on scene values, for the
//! diagnosis extensions) that the optimiser moves, and ties that make held parameters follow
//! fitted ones.

use crate::material::{Kind, Materials, PairMaterial, PAIR_NAMES};
use serde::Serialize;

/// One calibratable quantity.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Param {
    /// `particles.<kind>.modulus_pa` (the particle modulus E_c).
    ParticleModulus(Kind),
    /// `particles.<kind>.friction` (the particle friction coefficient; a pair uses the smaller
    /// of its two particles').
    ParticleFriction(Kind),
    /// Contact-bond strength of one pair (index into `PAIR_NAMES`): normal and shear move
    /// together (Table 6 gives normal = shear; a file with other ratios keeps its ratio).
    ContactBondStrength(usize),
    /// Parallel-bond modulus of all six pairs (Table 6 shares one value by all pairs; a file with
    /// per-pair values keeps their ratios: all are multiplied by one factor).
    ParallelBondModulus,
    /// Parallel-bond normal and shear strength of all six pairs (as above).
    ParallelBondStrength,
    /// Parallel-bond normal (tensile) strength of one pair (index into `PAIR_NAMES`): the
    /// per-pair freedom the additive steps need (a binder bridge to a WC grain need not be as
    /// strong as one between Co grains, nor equally strong in tension and in shear).
    PairParallelBondNormalStrength(usize),
    /// Parallel-bond shear strength of one pair.
    PairParallelBondShearStrength(usize),
    /// A numeric scene value by its `--set` path, e.g. `extensions.interface_strength_factor.wc`.
    Scene(String),
}

impl Param {
    /// The name used on the command line and in reports.
    pub fn name(&self) -> String {
        match self {
            Param::ParticleModulus(k) => format!("particles.{}.modulus_pa", k.name()),
            Param::ParticleFriction(k) => format!("particles.{}.friction", k.name()),
            Param::ContactBondStrength(i) => format!("pairs.{}.contact_bond_strength_pa", PAIR_NAMES[*i]),
            Param::ParallelBondModulus => "pairs.*.parallel_bond_modulus_pa".into(),
            Param::ParallelBondStrength => "pairs.*.parallel_bond_strength_pa".into(),
            Param::PairParallelBondNormalStrength(i) => format!("pairs.{}.parallel_bond_normal_strength_pa", PAIR_NAMES[*i]),
            Param::PairParallelBondShearStrength(i) => format!("pairs.{}.parallel_bond_shear_strength_pa", PAIR_NAMES[*i]),
            Param::Scene(p) => format!("scene.{p}"),
        }
    }

    /// Parses [`Param::name`]; a name that is none of the material ones is taken as a scene path
    /// (with or without the `scene.` prefix) and checked later against the scene.
    pub fn parse(s: &str) -> Result<Param, String> {
        let s = s.trim();
        if let Some(rest) = s.strip_prefix("particles.") {
            let (k, f) = rest
                .split_once('.')
                .ok_or_else(|| format!("`{s}`: expected particles.<Co|WC|Ni>.modulus_pa or particles.<Co|WC|Ni>.friction"))?;
            let kind = Kind::parse(k).ok_or_else(|| format!("`{s}`: unknown particle kind `{k}`"))?;
            return match f {
                "modulus_pa" => Ok(Param::ParticleModulus(kind)),
                "friction" => Ok(Param::ParticleFriction(kind)),
                _ => Err(format!(
                    "`{s}`: the calibratable particle fields are modulus_pa and friction (density is not calibrated)"
                )),
            };
        }
        if let Some(rest) = s.strip_prefix("pairs.") {
            let (p, f) = rest.split_once('.').ok_or_else(|| format!("`{s}`: expected pairs.<pair>.<field>"))?;
            if p == "*" {
                return match f {
                    "parallel_bond_modulus_pa" => Ok(Param::ParallelBondModulus),
                    "parallel_bond_strength_pa" => Ok(Param::ParallelBondStrength),
                    _ => Err(format!("`{s}`: expected pairs.*.parallel_bond_modulus_pa or pairs.*.parallel_bond_strength_pa")),
                };
            }
            let idx = pair_by_name(p).ok_or_else(|| format!("`{s}`: unknown pair `{p}` (expected one of {})", PAIR_NAMES.join(", ")))?;
            return match f {
                "contact_bond_strength_pa" => Ok(Param::ContactBondStrength(idx)),
                "parallel_bond_normal_strength_pa" => Ok(Param::PairParallelBondNormalStrength(idx)),
                "parallel_bond_shear_strength_pa" => Ok(Param::PairParallelBondShearStrength(idx)),
                _ => Err(format!(
                    "`{s}`: per-pair calibratable fields are contact_bond_strength_pa, parallel_bond_normal_strength_pa and parallel_bond_shear_strength_pa"
                )),
            };
        }
        let p = s.strip_prefix("scene.").unwrap_or(s);
        if p.is_empty() {
            return Err("empty parameter name".into());
        }
        Ok(Param::Scene(p.to_string()))
    }

    /// Unit of the value.
    pub fn unit(&self) -> &'static str {
        match self {
            Param::Scene(_) | Param::ParticleFriction(_) => "",
            _ => "Pa",
        }
    }

    /// Whether the optimiser moves this parameter on a linear scale (`v0 + x`) instead of the
    /// log scale (`v0 exp(x)`) of moduli and strengths: a friction coefficient starts at 0.05 for
    /// WC (Table 5), where a log step of 0.15 changes it by 0.008 and no test responds, while its
    /// effect on the strength is about linear in the coefficient itself.
    pub fn linear_scale(&self) -> bool {
        matches!(self, Param::ParticleFriction(_))
    }

    /// Whether a test can respond to this parameter on one side only: a bond strength (or a
    /// scene factor on strengths, a path that names a strength) changes nothing while another bond
    /// is the weakest link, and everything once it is lowered below it. `--jacobian mixed` takes
    /// central differences for these and forward ones for the smooth rest (moduli, friction,
    /// porosity and the other scene coefficients).
    pub fn one_sided(&self) -> bool {
        match self {
            Param::ContactBondStrength(_)
            | Param::ParallelBondStrength
            | Param::PairParallelBondNormalStrength(_)
            | Param::PairParallelBondShearStrength(_) => true,
            Param::Scene(p) => p.contains("strength"),
            Param::ParticleModulus(_) | Param::ParticleFriction(_) | Param::ParallelBondModulus => false,
        }
    }

    /// The value at optimiser coordinate `x` from the step's start value `v0`.
    pub fn value_at(&self, v0: f64, x: f64) -> f64 {
        if self.linear_scale() {
            v0 + x
        } else {
            v0 * x.exp()
        }
    }

    /// The optimiser coordinate of value `v` (the inverse of [`Param::value_at`]); -inf / inf
    /// for a bound the coordinate cannot reach.
    pub fn coordinate_of(&self, v0: f64, v: f64) -> f64 {
        if self.linear_scale() {
            v - v0
        } else if v > 0.0 && v0 > 0.0 {
            (v / v0).ln()
        } else if v <= 0.0 {
            f64::NEG_INFINITY
        } else {
            f64::INFINITY
        }
    }

    /// Default physical bounds of a fitted value, given its value in the calibration's start
    /// table (`start`, the paper's by default): a friction coefficient stays in [0.01, 1]; a
    /// modulus or strength within one order of magnitude of its start value (a fit that needs more
    /// is compensating for something the model lacks, and should say so at the bound instead of
    /// running off to values no material has); the extensions that the scene check holds to a
    /// range (additive porosity, rolling resistance and compliance >= 0, cluster size >= 1) keep
    /// it; other scene values are unbounded.
    pub fn default_bounds(&self, start: f64, factor: f64) -> (f64, f64) {
        match self {
            Param::ParticleFriction(_) => (0.01, 1.0),
            // the extensions the scene check holds to a range: their range (one table for both)
            Param::Scene(p) => (crate::scene::extension_lower_bound(p).unwrap_or(f64::NEG_INFINITY), f64::INFINITY),
            _ if factor.is_finite() && factor > 1.0 && start > 0.0 => (start / factor, start * factor),
            _ => (0.0, f64::INFINITY),
        }
    }
}

/// Index of a pair name in either spelling ("Co-WC" or "WC-Co").
pub fn pair_by_name(name: &str) -> Option<usize> {
    let (a, b) = name.split_once('-')?;
    let (a, b) = (Kind::parse(a)?, Kind::parse(b)?);
    Some(crate::material::pair_index(a, b))
}

/// The key of pair `idx` in a materials file (either spelling).
fn pair_key(m: &Materials, idx: usize) -> Option<String> {
    let (a, b) = PAIR_NAMES[idx].split_once('-').unwrap();
    let rev = format!("{b}-{a}");
    if m.pairs.contains_key(PAIR_NAMES[idx]) {
        Some(PAIR_NAMES[idx].to_string())
    } else if m.pairs.contains_key(&rev) {
        Some(rev)
    } else {
        None
    }
}

/// A point of parameter space: a full material table plus numeric scene overrides.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamSet {
    pub materials: Materials,
    /// `(path, value)` applied with `scene::apply_overrides` to every scene of the evaluation.
    pub overrides: Vec<(String, f64)>,
}

impl ParamSet {
    pub fn new(materials: Materials) -> ParamSet {
        ParamSet {
            materials,
            overrides: Vec::new(),
        }
    }

    /// The overrides as `path=value` strings.
    pub fn override_strings(&self) -> Vec<String> {
        self.overrides.iter().map(|(p, v)| format!("{p}={v:e}")).collect()
    }

    /// Current value of a parameter (NaN when it is not present).
    pub fn get(&self, p: &Param) -> f64 {
        let m = &self.materials;
        let pair = |i: usize| pair_key(m, i).and_then(|k| m.pairs.get(&k));
        let field = |i: usize, f: fn(&PairMaterial) -> f64| pair(i).map(f).unwrap_or(f64::NAN);
        match p {
            Param::ParticleModulus(k) => m.particles.get(k.name()).map(|x| x.modulus_pa).unwrap_or(f64::NAN),
            Param::ParticleFriction(k) => m.particles.get(k.name()).map(|x| x.friction).unwrap_or(f64::NAN),
            Param::ContactBondStrength(i) => field(*i, |x| x.contact_bond_normal_strength_pa),
            Param::ParallelBondModulus => field(0, |x| x.parallel_bond_modulus_pa),
            Param::ParallelBondStrength => field(0, |x| x.parallel_bond_normal_strength_pa),
            Param::PairParallelBondNormalStrength(i) => field(*i, |x| x.parallel_bond_normal_strength_pa),
            Param::PairParallelBondShearStrength(i) => field(*i, |x| x.parallel_bond_shear_strength_pa),
            Param::Scene(path) => self.overrides.iter().find(|(q, _)| q == path).map(|(_, v)| *v).unwrap_or(f64::NAN),
        }
    }

    /// Sets a parameter (see [`Param`] for how shared values move).
    pub fn set(&mut self, p: &Param, v: f64) {
        let old = self.get(p);
        let m = &mut self.materials;
        match p {
            Param::ParticleModulus(k) => {
                if let Some(x) = m.particles.get_mut(k.name()) {
                    x.modulus_pa = v;
                }
            }
            Param::ParticleFriction(k) => {
                if let Some(x) = m.particles.get_mut(k.name()) {
                    x.friction = v;
                }
            }
            Param::ContactBondStrength(i) => {
                if let Some(key) = pair_key(m, *i) {
                    let x = m.pairs.get_mut(&key).unwrap();
                    let ratio = if x.contact_bond_normal_strength_pa > 0.0 {
                        x.contact_bond_shear_strength_pa / x.contact_bond_normal_strength_pa
                    } else {
                        1.0
                    };
                    x.contact_bond_normal_strength_pa = v;
                    x.contact_bond_shear_strength_pa = v * ratio;
                }
            }
            Param::PairParallelBondNormalStrength(i) => {
                if let Some(key) = pair_key(m, *i) {
                    m.pairs.get_mut(&key).unwrap().parallel_bond_normal_strength_pa = v;
                }
            }
            Param::PairParallelBondShearStrength(i) => {
                if let Some(key) = pair_key(m, *i) {
                    m.pairs.get_mut(&key).unwrap().parallel_bond_shear_strength_pa = v;
                }
            }
            Param::ParallelBondModulus | Param::ParallelBondStrength => {
                let f = if old > 0.0 && old.is_finite() { v / old } else { 1.0 };
                for x in m.pairs.values_mut() {
                    if matches!(p, Param::ParallelBondModulus) {
                        x.parallel_bond_modulus_pa = if old > 0.0 { x.parallel_bond_modulus_pa * f } else { v };
                    } else if old > 0.0 {
                        x.parallel_bond_normal_strength_pa *= f;
                        x.parallel_bond_shear_strength_pa *= f;
                    } else {
                        x.parallel_bond_normal_strength_pa = v;
                        x.parallel_bond_shear_strength_pa = v;
                    }
                }
            }
            Param::Scene(path) => {
                if let Some(e) = self.overrides.iter_mut().find(|(q, _)| q == path) {
                    e.1 = v;
                } else {
                    self.overrides.push((path.clone(), v));
                }
            }
        }
    }
}

/// A held parameter that follows fitted ones: `target = start(target) x geometric mean over the
/// sources of current(source) / start(source)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tie {
    pub target: Param,
    pub sources: Vec<Param>,
    pub reason: String,
}

impl Tie {
    pub fn new(target: Param, sources: &[Param], reason: &str) -> Tie {
        Tie {
            target,
            sources: sources.to_vec(),
            reason: reason.into(),
        }
    }
    /// Applies the tie to `cur` relative to `start`.
    pub fn apply(&self, cur: &mut ParamSet, start: &ParamSet) {
        let mut lr = 0.0;
        for s in &self.sources {
            lr += (cur.get(s) / start.get(s)).ln();
        }
        let r = (lr / self.sources.len().max(1) as f64).exp();
        let v = start.get(&self.target) * r;
        if v.is_finite() {
            cur.set(&self.target, v);
        }
    }
    pub fn describe(&self) -> String {
        let src: Vec<String> = self.sources.iter().map(|s| s.name()).collect();
        if src.len() == 1 {
            format!("{} = start x ratio fitted for {}", self.target.name(), src[0])
        } else {
            format!("{} = start x geometric mean of the ratios fitted for {}", self.target.name(), src.join(" and "))
        }
    }
}

/// Applies ties in order.
pub fn apply_ties(cur: &mut ParamSet, start: &ParamSet, ties: &[Tie]) {
    for t in ties {
        t.apply(cur, start);
    }
}
