//! Specimen genesis (the paper's Figure 1, four steps) and the hexagonal verification packing.
//!
//! 1. `generate`: disks with radii uniform in [R_min, R_max] on the sites of a hexagonal lattice,
//!    each displaced at random by up to `lattice_jitter` of the spacing (uniform random positions
//!    with `lattice_jitter` 0), at reduced radii;
//! 2. radius growth and balancing inside four walls until the target porosity and a low mean
//!    unbalanced-force ratio are reached. No isotropic stress is installed or released: the packing
//!    stress is what the porosity gives (reported), and the bonds of step 4 take each pair's overlap
//!    as their reference, so the bonded specimen starts force-free;
//! 3. floaters (fewer than `floater_min_contacts` near pairs within the bond gap, walls counted)
//!    deleted, repeatedly;
//! 4. contact and parallel bonds installed on all pairs closer than `bond_gap_ratio` x their smaller
//!    radius, additive particles assigned (replacing Co at random, or in clusters with the
//!    `additive-clustering` extension); with the `additive-porosity` extension, vacancies are cut
//!    into the packing first ([`bonds::cut_vacancies`]), after step 3 and without repeating it, so
//!    particles next to vacancies can keep fewer than 3 bonds.

pub mod bonds;
pub mod generate;
pub mod hexagonal;

use crate::material::{Kind, PAIR_NAMES};
use crate::state::System;
use serde::Serialize;
use std::collections::BTreeMap;

/// A built specimen and its statistics.
#[derive(Debug, Clone)]
pub struct Specimen {
    pub system: System,
    pub stats: SpecimenStats,
}

/// Statistics written to specimen.json (key names are a contract).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SpecimenStats {
    pub particles: usize,
    pub particles_by_kind: BTreeMap<String, usize>,
    pub bonds: usize,
    pub bonds_by_pair: BTreeMap<String, usize>,
    pub bond_fraction_by_pair: BTreeMap<String, f64>,
    /// 1 - (disk area) / (box area).
    pub porosity: f64,
    /// Mean number of bonds per particle, 2 N_b / N_p.
    pub coordination: f64,
    pub unbalanced_force_ratio: f64,
    pub seed: u64,
    pub width_m: f64,
    pub height_m: f64,
    pub mean_radius_m: f64,
    pub floaters_deleted: usize,
    /// Particles of the finished specimen with fewer than 3 bonds (PFC's floater rule, which the
    /// genesis applies to contacts before the bonds are installed; for example particles next to
    /// the vacancies that `additive-porosity` cuts afterwards).
    pub particles_under_3_bonds: usize,
    /// Particles of the finished specimen with no bond at all (free grains; a vacancy next to a
    /// particle can leave it unbonded).
    pub unbonded_particles: usize,
    pub genesis_steps: u64,
    /// Mean isotropic stress of the packing when the bonds were installed, Pa. The bonds take the
    /// overlaps of that moment as their reference, so it is not locked into the bonded specimen.
    pub packing_stress_pa: f64,
}

impl SpecimenStats {
    pub fn from_system(sys: &System, width: f64, height: f64, seed: u64) -> SpecimenStats {
        let p = &sys.particles;
        let mut by_kind = BTreeMap::new();
        for k in Kind::ALL {
            by_kind.insert(k.name().to_string(), p.kind.iter().filter(|&&x| x == k as u8).count());
        }
        let mut by_pair: BTreeMap<String, usize> = PAIR_NAMES.iter().map(|n| (n.to_string(), 0)).collect();
        for b in &sys.bonds {
            *by_pair.get_mut(PAIR_NAMES[b.pair as usize]).unwrap() += 1;
        }
        let nb = sys.bonds.len().max(1) as f64;
        let frac = by_pair.iter().map(|(k, v)| (k.clone(), *v as f64 / nb)).collect();
        let area: f64 = p.radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
        let mut per_particle = vec![0u32; p.len()];
        for b in &sys.bonds {
            per_particle[b.i as usize] += 1;
            per_particle[b.j as usize] += 1;
        }
        SpecimenStats {
            particles: p.len(),
            particles_by_kind: by_kind,
            bonds: sys.bonds.len(),
            bonds_by_pair: by_pair,
            bond_fraction_by_pair: frac,
            porosity: 1.0 - area / (width * height),
            coordination: 2.0 * sys.bonds.len() as f64 / p.len().max(1) as f64,
            unbalanced_force_ratio: 0.0,
            seed,
            width_m: width,
            height_m: height,
            mean_radius_m: p.radius.iter().sum::<f64>() / p.len().max(1) as f64,
            floaters_deleted: 0,
            particles_under_3_bonds: per_particle.iter().filter(|&&n| n < 3).count(),
            unbonded_particles: per_particle.iter().filter(|&&n| n == 0).count(),
            genesis_steps: 0,
            packing_stress_pa: 0.0,
        }
    }
}

use crate::scene::{LoadedScene, Packing, Resolution};
use crate::state::Settings;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Which lab specimen to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpecimenShape {
    /// 30 x 6 mm (the bending specimen of the scene).
    Bending,
    /// 6 x 6 mm (the compression specimen of the scene).
    Compression,
}

/// Errors of genesis.
#[derive(Debug, thiserror::Error)]
pub enum GenesisError {
    #[error("specimen genesis failed: {0}")]
    Solver(#[from] crate::solver::SolverError),
    #[error("specimen genesis: {0}")]
    Invalid(String),
}

/// Effective porosity of a scene: the base porosity plus the `additive-porosity` extension.
pub fn effective_porosity(ls: &LoadedScene) -> f64 {
    ls.scene.effective_porosity()
}

/// Friction factor of the `matrix-friction` extension, `1 + c_wc wc_wt + c_ni ni_wt`.
pub fn friction_factor(ls: &LoadedScene) -> f64 {
    ls.scene.friction_factor()
}

/// Sets every particle's friction to its kind's table value times the `matrix-friction` factor.
pub fn apply_friction(p: &mut crate::state::Particles, ls: &LoadedScene) {
    let f = friction_factor(ls);
    for i in 0..p.len() {
        p.friction[i] = ls.table.particle[p.kind[i] as usize].friction * f;
    }
}

/// Solver settings of a scene for a given mean radius (skin scales with it).
pub fn settings_for(ls: &LoadedScene, mean_radius: f64) -> Settings {
    Settings {
        damping: ls.scene.solver.damping,
        dt_s: ls.scene.solver.dt_s,
        skin_m: ls.scene.solver.skin_ratio * mean_radius,
        kappa: ls.table.kappa,
        gravity_y: 0.0,
        rolling_mu: ls.scene.extensions.rolling_by_kind(),
    }
}

/// The most particles one specimen may hold (the full-size beam has about 91,000).
pub const MAX_PARTICLES: usize = 20_000_000;

/// Columns and rows of a hexagonal packing: the scene's where it sets them, else as many as fit.
fn hexagonal_grid(ls: &LoadedScene, w: f64, h: f64, mean_r: f64) -> (usize, usize) {
    let sp = &ls.scene.specimen;
    let (c, r) = hexagonal::fit_box(w, h, mean_r);
    (
        if sp.columns > 0 { sp.columns as usize } else { c },
        if sp.rows > 0 { sp.rows as usize } else { r },
    )
}

fn shape_name(shape: SpecimenShape) -> &'static str {
    match shape {
        SpecimenShape::Bending => "bending",
        SpecimenShape::Compression => "compression",
    }
}

/// Builds the bending or compression specimen of a scene at a resolution, with a seed.
/// Walls are not included (the lab test adds its own).
pub fn build(ls: &LoadedScene, shape: SpecimenShape, resolution: Resolution, seed: u64) -> Result<Specimen, GenesisError> {
    let s = &ls.scene;
    let (w, h) = match shape {
        SpecimenShape::Bending => (s.bending.length_m, s.bending.height_m),
        SpecimenShape::Compression => (s.compression.width_m, s.compression.height_m),
    };
    let mean_r = s.specimen.mean_radius_m * resolution.radius_scale();
    if s.specimen.packing == Packing::Random {
        let at = format!("at {} resolution", resolution.name());
        // the error names the scene and the side too thin (a `--set` of a side is a common cause)
        let side = match (shape, h <= w) {
            (SpecimenShape::Bending, true) => "bending.height_m",
            (SpecimenShape::Bending, false) => "bending.length_m",
            (SpecimenShape::Compression, true) => "compression.height_m",
            (SpecimenShape::Compression, false) => "compression.width_m",
        };
        crate::scene::check_particles_across(w.min(h), mean_r, s.specimen.radius_ratio, &at).map_err(|m| {
            GenesisError::Invalid(format!(
                "{}: field specimen.mean_radius_m (or {side}): {m}; make the specimen larger or take a finer resolution",
                ls.path.display()
            ))
        })?;
    }
    // the size of the specimen before anything is allocated
    let planned = match s.specimen.packing {
        Packing::Hexagonal => {
            let (c, r) = hexagonal_grid(ls, w, h, mean_r);
            (c as f64) * (r as f64)
        }
        Packing::Random => {
            let (rmin, rmax) = generate::radius_range(mean_r, s.specimen.radius_ratio);
            generate::disk_count_unrounded(w, h, rmin, rmax, s.specimen.porosity)
        }
    };
    if !(planned <= MAX_PARTICLES as f64) {
        let field = match s.specimen.packing {
            Packing::Hexagonal if s.specimen.columns > 0 || s.specimen.rows > 0 => "specimen.columns / specimen.rows",
            _ => "specimen.mean_radius_m",
        };
        return Err(GenesisError::Invalid(format!(
            "{field}: the {} specimen at {} resolution would hold {planned:.3e} particles, more than the {MAX_PARTICLES} one specimen may have",
            shape_name(shape),
            resolution.name()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let gap = s.specimen.bond_gap_ratio;
    let (mut particles, mut stats_extra) = match s.specimen.packing {
        Packing::Hexagonal => {
            let (c, r) = hexagonal_grid(ls, w, h, mean_r);
            (hexagonal::hexagonal_particles(c, r, mean_r, &ls.table), (0u64, 0.0, 0.0, 0usize))
        }
        Packing::Random => {
            // the packing is made at the base porosity; additive porosity is cut in as vacancies
            // below, so that specimens with and without it share their packing
            let porosity = s.specimen.porosity;
            let eff = effective_porosity(ls);
            if !(eff > 0.0 && eff < 1.0) {
                return Err(GenesisError::Invalid(format!(
                    "effective porosity {eff} (with additive-porosity) is outside (0, 1)"
                )));
            }
            // packed as the table's genesis particle (its Co unless it names another); the
            // kinds and bonds of step 4 take the table itself
            let gt = ls.table.for_genesis();
            let g = generate::GenesisParams {
                width_m: w,
                height_m: h,
                mean_radius_m: mean_r,
                radius_ratio: s.specimen.radius_ratio,
                porosity,
                balance_force_ratio: s.specimen.balance_force_ratio,
                floater_min_contacts: s.specimen.floater_min_contacts,
                contact_gap_ratio: gap,
                kappa: gt.kappa,
                lattice_jitter: s.specimen.lattice_jitter,
            };
            let packed = generate::pack_random(&g, &mut rng, &gt)?;
            let before = packed.particles.len() + packed.floaters_deleted;
            if 2 * packed.floaters_deleted > before {
                return Err(GenesisError::Invalid(format!(
                    "specimen.floater_min_contacts: deleting the particles with fewer than {} contacts removed {} of the {before} packed \
                     (porosity {porosity}): such a packing is no specimen; lower floater_min_contacts or the porosity",
                    s.specimen.floater_min_contacts, packed.floaters_deleted
                )));
            }
            (
                packed.particles,
                (packed.steps, packed.unbalanced_force_ratio, packed.locked_in_stress_pa, packed.floaters_deleted),
            )
        }
    };
    generate::spatial_sort(&mut particles);
    let pairs = bonds::near_pairs(&particles, gap);
    let counts = s.composition.counts(particles.len(), s.count_convention, &ls.table);
    bonds::assign_kinds(&mut particles, counts, s.extensions.additive_cluster_size, &pairs, &mut rng, &ls.table);
    let extra_porosity = effective_porosity(ls) - s.specimen.porosity;
    let pairs = if extra_porosity > 0.0 {
        // the surviving pairs, renumbered (the map is monotone, so their order is kept)
        let map = bonds::cut_vacancies(&mut particles, extra_porosity * w * h, seed);
        pairs.into_iter().filter_map(|(i, j)| Some((map[i as usize]?, map[j as usize]?))).collect()
    } else {
        pairs
    };
    apply_friction(&mut particles, ls);
    let scale = s.extensions.bond_scale();
    let (bond_list, params) = bonds::install_bonds(&particles, &pairs, &ls.table, &scale);
    let mut system = System {
        particles,
        bonds: bond_list,
        bond_params: params,
        walls: Vec::new(),
        settings: settings_for(ls, mean_r),
        step: 0,
        time_s: 0.0,
    };
    if ls.scene.solver.dt_s > 0.0 {
        system.settings.dt_s = ls.scene.solver.dt_s;
    }
    let mut stats = SpecimenStats::from_system(&system, w, h, seed);
    stats.genesis_steps = stats_extra.0;
    stats.unbalanced_force_ratio = stats_extra.1;
    stats.packing_stress_pa = stats_extra.2;
    stats.floaters_deleted = stats_extra.3;
    stats_extra.0 = 0;
    let _ = stats_extra;
    Ok(Specimen { system, stats })
}

/// [`build`] with a spinner on stderr unless `quiet` (genesis at full size takes a while).
pub fn build_with_progress(ls: &LoadedScene, shape: SpecimenShape, resolution: Resolution, seed: u64, quiet: bool) -> Result<Specimen, GenesisError> {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_message(format!("specimen genesis ({} resolution, seed {seed})", resolution.name()));
        b.enable_steady_tick(std::time::Duration::from_millis(200));
        b
    };
    let mut log = crate::progress::LineLog::new(quiet);
    log.line(&format!("specimen genesis ({} resolution, seed {seed})", resolution.name()));
    let r = build(ls, shape, resolution, seed);
    bar.finish_and_clear();
    if let Ok(sp) = &r {
        log.line(&format!("specimen built: {} particles, {} bonds", sp.stats.particles, sp.stats.bonds));
    }
    r
}
