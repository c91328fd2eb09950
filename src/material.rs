//! Particle kinds, the pair table and composition -> particle counts.
//!
//! Units: SI throughout (kg/m^3, Pa, m). The values of the reference study (Chen et al.,
//! Materials 2018, 11, 2319, Tables 5 and 6) live in `scenes/materials.ron`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The skeletal phases represented by particles. Cu-Sn (the binder) is represented by bonds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Kind {
    Co = 0,
    WC = 1,
    Ni = 2,
}

impl Kind {
    pub const ALL: [Kind; 3] = [Kind::Co, Kind::WC, Kind::Ni];
    pub fn name(self) -> &'static str {
        match self {
            Kind::Co => "Co",
            Kind::WC => "WC",
            Kind::Ni => "Ni",
        }
    }
    pub fn from_index(i: u8) -> Kind {
        match i {
            0 => Kind::Co,
            1 => Kind::WC,
            _ => Kind::Ni,
        }
    }
    pub fn parse(s: &str) -> Option<Kind> {
        match s {
            "Co" => Some(Kind::Co),
            "WC" => Some(Kind::WC),
            "Ni" => Some(Kind::Ni),
            _ => None,
        }
    }
}

/// The paper's six pair names, in the order of its Table 6 / Table 2.
pub const PAIR_NAMES: [&str; 6] = ["Co-Co", "WC-WC", "Co-WC", "Ni-Ni", "Co-Ni", "Ni-WC"];

/// Index (0..6) of the unordered pair (a, b) into [`PAIR_NAMES`]; symmetric by construction.
pub fn pair_index(a: Kind, b: Kind) -> usize {
    let (lo, hi) = if (a as u8) <= (b as u8) { (a, b) } else { (b, a) };
    match (lo, hi) {
        (Kind::Co, Kind::Co) => 0,
        (Kind::WC, Kind::WC) => 1,
        (Kind::Co, Kind::WC) => 2,
        (Kind::Ni, Kind::Ni) => 3,
        (Kind::Co, Kind::Ni) => 4,
        (Kind::WC, Kind::Ni) => 5,
        _ => unreachable!(),
    }
}

/// Particle (ball) micro-parameters of one kind (paper Table 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticleMaterial {
    /// Density of the particle material, kg/m^3 (Table 5 gives g/cm^3: 8.90 -> 8900).
    pub density_kg_m3: f64,
    /// Particle (contact) modulus E_c, Pa. Ball normal stiffness kn_ball = 2 t E_c (PFC2D).
    pub modulus_pa: f64,
    /// Coulomb friction coefficient of the ball surface.
    pub friction: f64,
}

impl ParticleMaterial {
    /// Range checks; the error names the field under `path` (`particles.Co`).
    fn check(&self, path: &str) -> Result<(), (String, String)> {
        let field = |f: &str| format!("{path}.{f}");
        if !(self.density_kg_m3 > 0.0 && self.density_kg_m3.is_finite()) {
            return Err((field("density_kg_m3"), format!("must be a positive number, got {}", self.density_kg_m3)));
        }
        if !(self.modulus_pa > 0.0 && self.modulus_pa.is_finite()) {
            return Err((field("modulus_pa"), format!("must be a positive number, got {}", self.modulus_pa)));
        }
        if !(self.friction >= 0.0 && self.friction.is_finite()) {
            return Err((field("friction"), format!("must be finite and >= 0, got {}", self.friction)));
        }
        Ok(())
    }
}

/// Bond micro-parameters of one unordered pair of kinds (paper Table 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairMaterial {
    /// Contact-bond normal (tensile) strength, Pa; converted to a force with area 2 R_min t.
    pub contact_bond_normal_strength_pa: f64,
    /// Contact-bond shear strength, Pa; converted to a force with area 2 R_min t.
    pub contact_bond_shear_strength_pa: f64,
    /// Parallel-bond modulus E_bar, Pa: kn_bar = E_bar / (R_A + R_B) (stiffness per area, Pa/m).
    pub parallel_bond_modulus_pa: f64,
    /// Parallel-bond normal (tensile) strength sigma_c, Pa.
    pub parallel_bond_normal_strength_pa: f64,
    /// Parallel-bond shear strength tau_c, Pa.
    pub parallel_bond_shear_strength_pa: f64,
}

impl PairMaterial {
    /// The fields of the four bond strengths, in the order of [`PairMaterial::strengths_pa`]
    /// (and of `state::StrengthUse`'s columns: contact-bond normal and shear, parallel-bond
    /// normal and shear).
    pub const STRENGTH_FIELDS: [&'static str; 4] = [
        "contact_bond_normal_strength_pa",
        "contact_bond_shear_strength_pa",
        "parallel_bond_normal_strength_pa",
        "parallel_bond_shear_strength_pa",
    ];
    /// The four bond strengths, Pa, in the order of [`PairMaterial::STRENGTH_FIELDS`].
    pub fn strengths_pa(&self) -> [f64; 4] {
        [
            self.contact_bond_normal_strength_pa,
            self.contact_bond_shear_strength_pa,
            self.parallel_bond_normal_strength_pa,
            self.parallel_bond_shear_strength_pa,
        ]
    }
}

/// A map whose keys must all differ: a key given twice is an error, not the last one silently
/// winning.
fn unique_keys<'de, D, V>(d: D) -> Result<BTreeMap<String, V>, D::Error>
where
    D: serde::Deserializer<'de>,
    V: Deserialize<'de>,
{
    struct Unique<V>(std::marker::PhantomData<V>);
    impl<'de, V: Deserialize<'de>> serde::de::Visitor<'de> for Unique<V> {
        type Value = BTreeMap<String, V>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a map of names to entries")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Self::Value, A::Error> {
            let mut out = BTreeMap::new();
            while let Some(k) = m.next_key::<String>()? {
                if out.contains_key(&k) {
                    return Err(serde::de::Error::custom(format!("`{k}` is given twice")));
                }
                let v = m.next_value()?;
                out.insert(k, v);
            }
            Ok(out)
        }
    }
    d.deserialize_map(Unique(std::marker::PhantomData))
}

/// The material table: three particle kinds, six pairs and the ratios the paper does not give.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Materials {
    /// Keyed by kind name: "Co", "WC", "Ni".
    #[serde(deserialize_with = "unique_keys")]
    pub particles: BTreeMap<String, ParticleMaterial>,
    /// Keyed by the paper's pair names ("Co-Co", "WC-WC", "Co-WC", "Ni-Ni", "Co-Ni", "Ni-WC");
    /// the reversed spelling ("WC-Co") is accepted as the same pair.
    #[serde(deserialize_with = "unique_keys")]
    pub pairs: BTreeMap<String, PairMaterial>,
    /// kappa = kn / ks of ball-ball contacts. Not in the paper; default 2.5 (Potyondy & Cundall 2004).
    #[serde(default = "default_kappa")]
    pub contact_stiffness_ratio: f64,
    /// kappa_bar = kn_bar / ks_bar of parallel bonds. Not in the paper; default 2.5.
    #[serde(default = "default_kappa")]
    pub parallel_bond_stiffness_ratio: f64,
    /// lambda, the parallel-bond radius multiplier (R_bar = lambda min(R_A, R_B)). Its value did not
    /// survive the text extraction of Table 6; default 1.0, the usual choice.
    #[serde(default = "default_lambda")]
    pub parallel_bond_radius_multiplier: f64,
    /// What genesis packs every disk as in steps 1-3 (before the kinds are assigned), where that
    /// is not this table's Co particle and `contact_stiffness_ratio`. `gpu-dem calibrate` writes
    /// its start table's here: it packs each specimen once with the start table and gives it
    /// each point's materials after, so a table it fitted builds those same specimens again
    /// (`predict`, `validate`, the lab commands) only when packed as the start table was. Absent
    /// (the usual case): the table's own Co.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub genesis: Option<GenesisMaterial>,
}

/// The particle genesis packs as ([`Materials::genesis`]): the packing's stiffness, mass and
/// friction, and so its locked-in stress and its geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenesisMaterial {
    pub particle: ParticleMaterial,
    pub contact_stiffness_ratio: f64,
}

fn default_kappa() -> f64 {
    2.5
}
fn default_lambda() -> f64 {
    1.0
}

/// Ready-to-use per-kind and per-pair tables, indexed by `Kind as usize` and [`pair_index`].
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialTable {
    pub particle: [ParticleMaterial; 3],
    pub pair: [PairMaterial; 6],
    pub kappa: f64,
    pub kappa_bar: f64,
    pub lambda: f64,
    /// [`Materials::genesis`]: the particle and kappa genesis packs with, if not Co's.
    pub genesis: Option<GenesisMaterial>,
}

impl MaterialTable {
    /// The table genesis packs with (steps 1-3): this one with its Co particle and kappa
    /// replaced by the genesis entry, if it has one.
    pub fn for_genesis(&self) -> MaterialTable {
        let mut t = self.clone();
        if let Some(g) = &self.genesis {
            t.particle[Kind::Co as usize] = g.particle.clone();
            t.kappa = g.contact_stiffness_ratio;
        }
        t
    }
}

impl Materials {
    /// What genesis packs this table's specimens as: its `genesis` entry, else its Co particle
    /// and kappa (None if it has no Co).
    pub fn genesis_material(&self) -> Option<GenesisMaterial> {
        self.genesis.clone().or_else(|| {
            self.particles.get(Kind::Co.name()).map(|p| GenesisMaterial {
                particle: p.clone(),
                contact_stiffness_ratio: self.contact_stiffness_ratio,
            })
        })
    }

    /// Looks up a pair by either spelling ("Co-WC" or "WC-Co").
    pub fn find_pair(&self, a: Kind, b: Kind) -> Option<&PairMaterial> {
        self.find_pair_entry(a, b).map(|(_, p)| p)
    }

    /// [`Materials::find_pair`] with the pair's name as the file spells it.
    fn find_pair_entry(&self, a: Kind, b: Kind) -> Option<(&str, &PairMaterial)> {
        let k1 = format!("{}-{}", a.name(), b.name());
        let k2 = format!("{}-{}", b.name(), a.name());
        let (k, p) = self.pairs.get_key_value(&k1).or_else(|| self.pairs.get_key_value(&k2))?;
        Some((k.as_str(), p))
    }

    /// Resolves names into the indexed table; returns the missing or invalid field path on error.
    pub fn table(&self) -> Result<MaterialTable, (String, String)> {
        for key in self.particles.keys() {
            if Kind::parse(key).is_none() {
                return Err((format!("particles.{key}"), "unknown particle kind (expected Co, WC or Ni)".into()));
            }
        }
        let mut particles = Vec::new();
        for k in Kind::ALL {
            let p = self
                .particles
                .get(k.name())
                .ok_or_else(|| (format!("particles.{}", k.name()), format!("missing particle kind {}", k.name())))?;
            p.check(&format!("particles.{}", k.name()))?;
            particles.push(p.clone());
        }
        for key in self.pairs.keys() {
            let Some((a, b)) = key.split_once('-').filter(|(a, b)| Kind::parse(a).is_some() && Kind::parse(b).is_some()) else {
                return Err((format!("pairs.{key}"), "unknown pair name (expected two of Co, WC, Ni joined by '-')".into()));
            };
            // both spellings of one pair: which one holds would be a silent choice
            let other = format!("{b}-{a}");
            if a != b && self.pairs.contains_key(&other) {
                return Err((format!("pairs.{key}"), format!("the pair is given twice, as {key} and as {other}: keep one")));
            }
        }
        let mut pairs: Vec<Option<PairMaterial>> = vec![None; 6];
        for a in Kind::ALL {
            for b in Kind::ALL {
                let idx = pair_index(a, b);
                if pairs[idx].is_some() {
                    continue;
                }
                let name = PAIR_NAMES[idx];
                // errors name the pair as the file spells it ("WC-Co" or "Co-WC"), so that the
                // field's line is found
                let (spelt, p) = self
                    .find_pair_entry(a, b)
                    .ok_or_else(|| (format!("pairs.{name}"), format!("missing pair {name} in the material table")))?;
                let path = |f: &str| format!("pairs.{spelt}.{f}");
                for (f, v) in PairMaterial::STRENGTH_FIELDS.into_iter().zip(p.strengths_pa()) {
                    if !(v >= 0.0 && v.is_finite()) {
                        return Err((path(f), format!("must be finite and >= 0, got {v}")));
                    }
                }
                if !(p.parallel_bond_modulus_pa >= 0.0 && p.parallel_bond_modulus_pa.is_finite()) {
                    return Err((
                        path("parallel_bond_modulus_pa"),
                        format!("must be finite and >= 0, got {}", p.parallel_bond_modulus_pa),
                    ));
                }
                pairs[idx] = Some(p.clone());
            }
        }
        for (f, v) in [
            ("contact_stiffness_ratio", self.contact_stiffness_ratio),
            ("parallel_bond_stiffness_ratio", self.parallel_bond_stiffness_ratio),
            ("parallel_bond_radius_multiplier", self.parallel_bond_radius_multiplier),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err((f.to_string(), format!("must be a positive number, got {v}")));
            }
        }
        if let Some(g) = &self.genesis {
            g.particle.check("genesis.particle")?;
            if !(g.contact_stiffness_ratio > 0.0 && g.contact_stiffness_ratio.is_finite()) {
                return Err((
                    "genesis.contact_stiffness_ratio".into(),
                    format!("must be a positive number, got {}", g.contact_stiffness_ratio),
                ));
            }
        }
        Ok(MaterialTable {
            particle: [particles[0].clone(), particles[1].clone(), particles[2].clone()],
            pair: pairs.into_iter().map(|p| p.unwrap()).collect::<Vec<_>>().try_into().unwrap(),
            kappa: self.contact_stiffness_ratio,
            kappa_bar: self.parallel_bond_stiffness_ratio,
            lambda: self.parallel_bond_radius_multiplier,
            genesis: self.genesis.clone(),
        })
    }
}

/// Composition in wt% of CoX (Co70-Cu27-Sn3), WC and Ni.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Composition {
    pub cox_wt: f64,
    pub wc_wt: f64,
    #[serde(default)]
    pub ni_wt: f64,
}

/// Co content of CoX in wt (Co70-Cu27-Sn3).
pub const CO_SHARE_OF_COX: f64 = 0.70;

/// How many particles of each kind a composition gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum CountConvention {
    /// The paper's: additive particles = wt% / 70% of all particles, no density correction
    /// (reproduces Table 1: 12,550 WC particles of 87,852 for 10 wt% WC).
    #[default]
    Paper,
    /// Density-correct: particles are in the ratio of the skeletal phases' volumes
    /// (Co = 0.70 cox_wt / rho_Co, WC = wc_wt / rho_WC, Ni = ni_wt / rho_Ni).
    Volume,
}

impl Composition {
    pub fn label(&self) -> String {
        let mut s = format!("CoX{}", trim(self.cox_wt));
        if self.wc_wt > 0.0 {
            s += &format!("-WC{}", trim(self.wc_wt));
        }
        if self.ni_wt > 0.0 {
            s += &format!("-Ni{}", trim(self.ni_wt));
        }
        s
    }

    /// Error text if the composition is not valid wt% summing to 100.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (f, v) in [("cox_wt", self.cox_wt), ("wc_wt", self.wc_wt), ("ni_wt", self.ni_wt)] {
            if !(0.0..=100.0).contains(&v) {
                return Err((f.into(), format!("{v} is not a wt% in [0, 100]")));
            }
        }
        let sum = self.cox_wt + self.wc_wt + self.ni_wt;
        if (sum - 100.0).abs() > 1e-6 {
            return Err((
                "cox_wt".into(),
                format!(
                    "composition sums to {sum} wt% (cox_wt {} + wc_wt {} + ni_wt {}), not 100",
                    self.cox_wt, self.wc_wt, self.ni_wt
                ),
            ));
        }
        Ok(())
    }

    /// Number fractions (Co, WC, Ni) of particles under a convention.
    pub fn number_fractions(&self, conv: CountConvention, table: &MaterialTable) -> [f64; 3] {
        match conv {
            CountConvention::Paper => {
                let wc = self.wc_wt / 100.0 / CO_SHARE_OF_COX;
                let ni = self.ni_wt / 100.0 / CO_SHARE_OF_COX;
                [1.0 - wc - ni, wc, ni]
            }
            CountConvention::Volume => {
                let v_co = CO_SHARE_OF_COX * self.cox_wt / table.particle[0].density_kg_m3;
                let v_wc = self.wc_wt / table.particle[1].density_kg_m3;
                let v_ni = self.ni_wt / table.particle[2].density_kg_m3;
                let s = v_co + v_wc + v_ni;
                [v_co / s, v_wc / s, v_ni / s]
            }
        }
    }

    /// Particle counts (Co, WC, Ni) of `total` particles; additive counts are rounded to the nearest
    /// integer (12,550.3 -> 12,550), Co takes the rest.
    pub fn counts(&self, total: usize, conv: CountConvention, table: &MaterialTable) -> [usize; 3] {
        let f = self.number_fractions(conv, table);
        let wc = ((f[1] * total as f64).round() as usize).min(total);
        let ni = ((f[2] * total as f64).round() as usize).min(total - wc);
        [total - wc - ni, wc, ni]
    }
}

fn trim(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{}", v.round() as i64)
    } else {
        format!("{v}")
    }
}
