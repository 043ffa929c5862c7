//! Scene files: geometry, materials, insertion, explicit particles, time step, end time and
//! output cadence. `RawScene` mirrors the TOML; `Scene` is the validated, resolved form.

use super::{from_value, overrides, ConfigError};
use crate::balance::{Scheme, WeightModel, Weights};
use crate::dem::insertion::InsertionPlan;
use crate::dem::material::{Material, PairTable, RollingLaw, TangentialModel};
use crate::dem::neighbour::CellGrid;
use crate::dem::particles::{ParticleState, V3};
use crate::dem::stability::{hertz_duration, rayleigh_time, StepLimits};
use crate::dem::walls::{box_planes, capped_cylinder, vblender, Motion, Rectangle, Shape, Wall};
use crate::dem::Physics;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawScene {
    pub name: String,
    /// Which scene metrics to compute: "packing" or "generic".
    #[serde(default)]
    pub case: Option<String>,
    /// Time step (s). Optional when `dt_rayleigh` is given.
    #[serde(default)]
    pub dt: Option<f64>,
    /// Time step as a fraction of the Rayleigh time (at the smallest radius, over every
    /// material in use, after `youngs_modulus_divisor`); when given it sets the step and `dt`
    /// is ignored, so a sweep can override a preset's `dt`.
    #[serde(default)]
    pub dt_rayleigh: Option<f64>,
    /// Every material's Young's modulus is divided by this (default 1): the usual speed trick,
    /// as one key a sweep can vary.
    #[serde(default)]
    pub youngs_modulus_divisor: Option<f64>,
    pub end_time: f64,
    #[serde(default)]
    pub gravity: Option<[f64; 3]>,
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub allow_unsafe_dt: bool,
    pub domain: RawBox,
    #[serde(default)]
    pub neighbour: RawNeighbour,
    pub materials: BTreeMap<String, RawMaterial>,
    #[serde(default)]
    pub contact: RawContact,
    #[serde(default)]
    pub walls: Vec<RawWall>,
    #[serde(default)]
    pub insertion: Vec<RawInsertion>,
    #[serde(default)]
    pub particles: Vec<RawParticle>,
    #[serde(default)]
    pub output: RawOutput,
    #[serde(default)]
    pub safety: RawSafety,
    #[serde(default)]
    pub balance: RawBalance,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawBox {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct RawNeighbour {
    /// Verlet skin in metres; default 0.2 of the largest diameter.
    pub skin: Option<f64>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawMaterial {
    pub density: f64,
    pub youngs_modulus: f64,
    pub poisson: f64,
    pub restitution: f64,
    pub friction: f64,
    #[serde(default)]
    pub rolling_friction: f64,
}

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct RawContact {
    /// Rolling resistance model of every pair with rolling friction: none, constant, viscous, epsd.
    pub rolling: Option<String>,
    /// EPSD viscous damping ratio (default 0.3).
    pub rolling_damping: Option<f64>,
    /// Tangential law of every contact: "history" (Mindlin spring with Coulomb limit, the
    /// default) or "none" (frictionless normal-only contacts: friction treated as 0, no
    /// tangential history, the tangential code compiled out of the force loop).
    pub tangential: Option<String>,
    #[serde(default)]
    pub pairs: Vec<RawPair>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawPair {
    pub materials: [String; 2],
    pub rolling: String,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields, tag = "type", rename_all = "lowercase")]
pub enum RawWall {
    Plane {
        #[serde(default)]
        name: Option<String>,
        point: [f64; 3],
        normal: [f64; 3],
        material: String,
        #[serde(default)]
        rotate: Option<RawRotation>,
        #[serde(default)]
        active: Option<[f64; 2]>,
    },
    /// The inside of a cylinder from `ends[0]` to `ends[1]`; with `caps` (default true) also
    /// the two end discs (walls `<name>.mantle`, `<name>.cap0`, `<name>.cap1`).
    Cylinder {
        #[serde(default)]
        name: Option<String>,
        ends: [[f64; 3]; 2],
        radius: f64,
        #[serde(default)]
        caps: Option<bool>,
        material: String,
        #[serde(default)]
        rotate: Option<RawRotation>,
        #[serde(default)]
        active: Option<[f64; 2]>,
    },
    /// A finite two-sided plate: centre, normal, in-plane unit `u` (v = normal x u) and
    /// half-extents along u and v.
    Rectangle {
        #[serde(default)]
        name: Option<String>,
        centre: [f64; 3],
        normal: [f64; 3],
        u: [f64; 3],
        half_extents: [f64; 2],
        material: String,
        #[serde(default)]
        rotate: Option<RawRotation>,
        #[serde(default)]
        active: Option<[f64; 2]>,
    },
    /// The V-blender vessel: two capped cylindrical arms of inner `radius` and `length` (apex
    /// to cap along each axis), each `half_angle` degrees from `bisector` (pointing up into the
    /// V), in the plane of `bisector` and `spread` (towards arm A), mitred at the apex.
    Vblender {
        #[serde(default)]
        name: Option<String>,
        apex: [f64; 3],
        bisector: [f64; 3],
        spread: [f64; 3],
        half_angle: f64,
        radius: f64,
        length: f64,
        material: String,
        #[serde(default)]
        rotate: Option<RawRotation>,
        #[serde(default)]
        active: Option<[f64; 2]>,
    },
    /// Six inward-facing planes.
    Box {
        #[serde(default)]
        name: Option<String>,
        min: [f64; 3],
        max: [f64; 3],
        material: String,
    },
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawRotation {
    pub point: [f64; 3],
    pub axis: [f64; 3],
    /// rad/s
    #[serde(default)]
    pub omega: Option<f64>,
    #[serde(default)]
    pub rpm: Option<f64>,
    /// Simulated time at which the rotation starts (default 0; at rest before).
    #[serde(default)]
    pub start: Option<f64>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawInsertion {
    pub region: RawBox,
    pub count: usize,
    #[serde(default)]
    pub per_batch: Option<usize>,
    #[serde(default)]
    pub first: f64,
    #[serde(default)]
    pub every: Option<f64>,
    #[serde(default)]
    pub radius: Option<f64>,
    #[serde(default)]
    pub diameter: Option<f64>,
    /// Polydisperse: radius drawn uniformly in [lo, hi].
    #[serde(default)]
    pub radius_range: Option<[f64; 2]>,
    pub material: String,
    #[serde(default)]
    pub velocity: Option<[f64; 3]>,
    #[serde(default)]
    pub jitter: Option<f64>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawParticle {
    pub position: [f64; 3],
    #[serde(default)]
    pub velocity: Option<[f64; 3]>,
    #[serde(default)]
    pub spin: Option<[f64; 3]>,
    pub radius: f64,
    pub material: String,
}

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    /// Simulated seconds between samples (time series, progress, VTU frames).
    pub every: Option<f64>,
    /// Write VTU frames and a .pvd series.
    #[serde(default)]
    pub vtu: bool,
    /// Simulated seconds between VTU frames (default: `every`).
    pub vtu_every: Option<f64>,
    pub dir: Option<String>,
}

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct RawSafety {
    /// Speed in m/s above which the run stops as exploded (default: 10x the fastest expected).
    pub max_speed: Option<f64>,
}

/// `[balance]`: ranks, decomposition and load balancing. Every key is optional; the defaults
/// are one rank and no balancing.
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub struct RawBalance {
    /// Rank count R (virtual ranks in process); default 1.
    pub ranks: Option<i64>,
    /// Partitioner registry name (partitioners::NAMES); default "sfc-morton".
    pub partitioner: Option<String>,
    /// Edge of the background grid's cells in metres, at least the neighbour cutoff
    /// 2 r_max + skin; default: the neighbour grid's cell.
    pub cell_size: Option<f64>,
    /// Cell weight model: "linear" (alpha n + beta) or "quadratic" (alpha n^2 + beta).
    pub weight: Option<String>,
    pub alpha: Option<f64>,
    pub beta: Option<f64>,
    /// "none", "once", "frequent" or "dynamic".
    pub scheme: Option<String>,
    /// Simulated time of the single rebalance (scheme once).
    pub at: Option<f64>,
    /// Simulated seconds between rebalances (frequent) or between checks (dynamic).
    pub every: Option<f64>,
    /// Dynamic threshold epsilon: rebalance when L_max - L_min > epsilon L_avg.
    pub threshold: Option<f64>,
}

/// The resolved `[balance]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct Balance {
    pub ranks: usize,
    pub partitioner: String,
    pub cell_size: f64,
    pub weights: Weights,
    pub scheme: Scheme,
}

/// Defaults of `[balance]`. The partitioner is the Morton curve because p4est, which Lethe
/// (the paper's code) balances with, orders its octree along it. alpha/beta = 50 is the
/// paper's best linear weight (figure 3: global minimum at alpha/beta = 50); the threshold 0.8
/// is the value the paper uses for every dynamic run.
pub const DEFAULT_PARTITIONER: &str = "sfc-morton";
pub const DEFAULT_ALPHA: f64 = 50.0;
pub const DEFAULT_BETA: f64 = 1.0;
pub const DEFAULT_THRESHOLD: f64 = 0.8;

fn resolve_balance(c: &Check, raw: &RawBalance, phys: &Physics) -> Result<Balance, ConfigError> {
    let ranks = raw.ranks.unwrap_or(1);
    if ranks < 1 {
        return Err(c.err("balance.ranks", format!("= {ranks}: must be at least 1")));
    }
    let ranks = ranks as usize;
    let partitioner = raw
        .partitioner
        .clone()
        .unwrap_or_else(|| DEFAULT_PARTITIONER.to_string());
    if let Err(e) = partitioners::by_name(&partitioner) {
        return Err(c.err("balance.partitioner", e.to_string()));
    }
    let cutoff = 2.0 * phys.max_radius + phys.skin;
    let cell_size = match raw.cell_size {
        None => phys.neighbour_grid().size,
        Some(v) => {
            c.positive("balance.cell_size", v)?;
            if v < cutoff {
                return Err(c.err(
                    "balance.cell_size",
                    format!("= {v}: must be at least the neighbour cutoff 2 r_max + skin = {cutoff:e} m (the ghost layer is one cell)"),
                ));
            }
            v
        }
    };
    let cells = CellGrid::new(phys.bounds.0, phys.bounds.1, cell_size).n_cells();
    if ranks > cells {
        return Err(c.err(
            "balance.ranks",
            format!("= {ranks}: more ranks than background cells ({cells})"),
        ));
    }
    let w = raw.weight.as_deref().unwrap_or("linear");
    let model = WeightModel::parse(w).ok_or_else(|| {
        c.err(
            "balance.weight",
            format!(
                "unknown weight model \"{w}\"; allowed: {}",
                WeightModel::NAMES.join(", ")
            ),
        )
    })?;
    let alpha = raw.alpha.unwrap_or(DEFAULT_ALPHA);
    let beta = raw.beta.unwrap_or(DEFAULT_BETA);
    c.non_negative("balance.alpha", alpha)?;
    c.non_negative("balance.beta", beta)?;
    if alpha + beta <= 0.0 {
        return Err(c.err(
            "balance.alpha",
            "alpha and beta are both 0: every cell would weigh nothing",
        ));
    }
    // Keys a scheme does not use are accepted and ignored, so an experiment matrix can vary
    // `scheme` over a scene that sets `every`, `at` and `threshold` once.
    let scheme = match raw.scheme.as_deref().unwrap_or("none") {
        "none" => Scheme::None,
        "once" => {
            let at = raw.at.ok_or_else(|| {
                c.err(
                    "balance.at",
                    "scheme \"once\" needs `at` (simulated seconds)",
                )
            })?;
            c.non_negative("balance.at", at)?;
            Scheme::Once { at }
        }
        s @ ("frequent" | "dynamic") => {
            let every = raw.every.ok_or_else(|| {
                c.err(
                    "balance.every",
                    format!("scheme \"{s}\" needs `every` (simulated seconds)"),
                )
            })?;
            c.positive("balance.every", every)?;
            if s == "frequent" {
                Scheme::Frequent { every }
            } else {
                let threshold = raw.threshold.unwrap_or(DEFAULT_THRESHOLD);
                c.non_negative("balance.threshold", threshold)?;
                Scheme::Dynamic { every, threshold }
            }
        }
        other => {
            return Err(c.err(
                "balance.scheme",
                format!(
                    "unknown scheme \"{other}\"; allowed: {}",
                    Scheme::NAMES.join(", ")
                ),
            ))
        }
    };
    Ok(Balance {
        ranks,
        partitioner,
        cell_size,
        weights: Weights { model, alpha, beta },
        scheme,
    })
}

/// The scene metrics family.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaseKind {
    Packing,
    Generic,
    Drum,
    Silo,
    Vblender,
}

#[derive(Clone, Debug)]
pub struct Output {
    pub every: f64,
    pub vtu: bool,
    pub vtu_every: f64,
    pub dir: String,
}

/// A validated scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub file: String,
    pub name: String,
    pub case: CaseKind,
    pub phys: Physics,
    pub materials: Vec<Material>,
    pub particles: Vec<ParticleState>,
    pub insertion: Vec<InsertionPlan>,
    pub end_time: f64,
    pub seed: u64,
    pub output: Output,
    pub limits: StepLimits,
    pub balance: Balance,
    /// The resolved TOML document (after overrides), for provenance.
    pub doc: toml::Value,
}

/// Reads a scene file and applies `--set` overrides.
pub fn load_scene(path: &Path, sets: &[String]) -> Result<Scene, ConfigError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: file.clone(),
        key: String::new(),
        message: format!("cannot read: {e}"),
    })?;
    parse_scene(&file, &text, sets)
}

/// Parses scene text (`file` names it in errors).
pub fn parse_scene(file: &str, text: &str, sets: &[String]) -> Result<Scene, ConfigError> {
    let mut doc: toml::Value = toml::from_str(text).map_err(|e| ConfigError {
        file: file.to_string(),
        key: String::new(),
        message: e.to_string(),
    })?;
    overrides::apply_all(file, &mut doc, sets)?;
    let raw: RawScene = from_value(file, doc.clone())?;
    resolve(file, raw, doc)
}

struct Check<'a> {
    file: &'a str,
}

impl Check<'_> {
    fn err(&self, key: impl Into<String>, message: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.file.to_string(),
            key: key.into(),
            message: message.into(),
        }
    }
    fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("= {v}: must be a finite number > 0")))
        }
    }
    fn non_negative(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("= {v}: must be a finite number >= 0")))
        }
    }
    fn range(&self, key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.err(key, format!("= {v}: {what}")))
        }
    }
    fn finite3(&self, key: &str, v: [f64; 3]) -> Result<V3, ConfigError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(V3::from(v))
        } else {
            Err(self.err(key, format!("= {v:?}: all three components must be finite")))
        }
    }
    /// A finite non-zero vector, normalised.
    fn unit(&self, key: &str, v: [f64; 3]) -> Result<V3, ConfigError> {
        let x = self.finite3(key, v)?;
        if x.norm() == 0.0 {
            return Err(self.err(key, "must not be the zero vector"));
        }
        Ok(x.normalize())
    }
    fn material(
        &self,
        key: &str,
        name: &str,
        index: &BTreeMap<String, u16>,
    ) -> Result<u16, ConfigError> {
        index.get(name).copied().ok_or_else(|| {
            let names: Vec<&str> = index.keys().map(|s| s.as_str()).collect();
            self.err(
                key,
                format!("unknown material \"{name}\"; defined: {}", names.join(", ")),
            )
        })
    }
}

fn resolve(file: &str, raw: RawScene, doc: toml::Value) -> Result<Scene, ConfigError> {
    let c = Check { file };
    match (raw.dt, raw.dt_rayleigh) {
        (None, None) => {
            return Err(c.err(
                "dt",
                "missing: give dt (seconds) or dt_rayleigh (a fraction of the Rayleigh time)",
            ))
        }
        (Some(dt), None) => c.positive("dt", dt)?,
        (_, Some(f)) => c.positive("dt_rayleigh", f)?,
    }
    let y_divisor = raw.youngs_modulus_divisor.unwrap_or(1.0);
    c.positive("youngs_modulus_divisor", y_divisor)?;
    c.non_negative("end_time", raw.end_time)?;
    let case = match raw.case.as_deref().unwrap_or("generic") {
        "packing" => CaseKind::Packing,
        "generic" => CaseKind::Generic,
        "drum" => CaseKind::Drum,
        "silo" => CaseKind::Silo,
        "vblender" => CaseKind::Vblender,
        other => {
            return Err(c.err(
                "case",
                format!(
                    "unknown case \"{other}\"; allowed: packing, generic, drum, silo, vblender"
                ),
            ))
        }
    };
    let gravity = c.finite3("gravity", raw.gravity.unwrap_or([0.0, 0.0, -9.81]))?;
    let lo = c.finite3("domain.min", raw.domain.min)?;
    let hi = c.finite3("domain.max", raw.domain.max)?;
    if (0..3).any(|k| lo[k] >= hi[k]) {
        return Err(c.err(
            "domain",
            format!(
                "min {:?} must be below max {:?} on every axis",
                raw.domain.min, raw.domain.max
            ),
        ));
    }

    // Materials, indexed in name order (deterministic).
    if raw.materials.is_empty() {
        return Err(c.err("materials", "at least one material is needed"));
    }
    let mut index = BTreeMap::new();
    let mut materials = Vec::new();
    for (name, m) in &raw.materials {
        let k = |f: &str| format!("materials.{name}.{f}");
        c.positive(&k("density"), m.density)?;
        c.positive(&k("youngs_modulus"), m.youngs_modulus)?;
        c.range(
            &k("poisson"),
            m.poisson,
            -0.999,
            0.5,
            "Poisson's ratio must be in (-1, 0.5]",
        )?;
        c.range(
            &k("restitution"),
            m.restitution,
            0.0,
            1.0,
            "restitution must be in [0, 1]",
        )?;
        c.non_negative(&k("friction"), m.friction)?;
        c.non_negative(&k("rolling_friction"), m.rolling_friction)?;
        index.insert(name.clone(), materials.len() as u16);
        materials.push(Material {
            name: name.clone(),
            density: m.density,
            youngs_modulus: m.youngs_modulus / y_divisor,
            poisson: m.poisson,
            restitution: m.restitution,
            friction: m.friction,
            rolling_friction: m.rolling_friction,
        });
    }

    let law_of = |key: &str, s: &str| {
        RollingLaw::parse(s).ok_or_else(|| {
            c.err(
                key,
                format!(
                    "unknown rolling model \"{s}\"; allowed: {}",
                    RollingLaw::NAMES.join(", ")
                ),
            )
        })
    };
    let default_law = law_of(
        "contact.rolling",
        raw.contact.rolling.as_deref().unwrap_or("constant"),
    )?;
    let rolling_damping = raw.contact.rolling_damping.unwrap_or(0.3);
    c.non_negative("contact.rolling_damping", rolling_damping)?;
    let mut pair_laws = BTreeMap::new();
    for (n, p) in raw.contact.pairs.iter().enumerate() {
        let key = format!("contact.pairs[{n}]");
        let a = c.material(&format!("{key}.materials"), &p.materials[0], &index)?;
        let b = c.material(&format!("{key}.materials"), &p.materials[1], &index)?;
        let law = law_of(&format!("{key}.rolling"), &p.rolling)?;
        pair_laws.insert((a.min(b), a.max(b)), law);
    }
    let tangential = match raw.contact.tangential.as_deref() {
        None => TangentialModel::History,
        Some(s) => TangentialModel::parse(s).ok_or_else(|| {
            c.err(
                "contact.tangential",
                format!(
                    "unknown tangential model \"{s}\"; allowed: {}",
                    TangentialModel::NAMES.join(", ")
                ),
            )
        })?,
    };
    let table = PairTable::new(&materials, rolling_damping, |a, b| {
        *pair_laws
            .get(&(a.min(b) as u16, a.max(b) as u16))
            .unwrap_or(&default_law)
    })
    .with_tangential(tangential);

    // Walls.
    let mut walls = Vec::new();
    for (n, w) in raw.walls.iter().enumerate() {
        let key = format!("walls[{n}]");
        match w {
            RawWall::Plane {
                name,
                point,
                normal,
                material,
                rotate,
                active,
            } => {
                let nrm = c.unit(&format!("{key}.normal"), *normal)?;
                walls.push(Wall {
                    name: name.clone().unwrap_or_else(|| format!("plane{n}")),
                    shape: Shape::Plane {
                        point: c.finite3(&format!("{key}.point"), *point)?,
                        normal: nrm,
                    },
                    material: c.material(&format!("{key}.material"), material, &index)?,
                    motion: wall_motion(&c, &key, rotate)?,
                    active: wall_active(&c, &key, active)?,
                });
            }
            RawWall::Cylinder {
                name,
                ends,
                radius,
                caps,
                material,
                rotate,
                active,
            } => {
                let a = c.finite3(&format!("{key}.ends[0]"), ends[0])?;
                let b = c.finite3(&format!("{key}.ends[1]"), ends[1])?;
                if (b - a).norm() == 0.0 {
                    return Err(c.err(format!("{key}.ends"), "the two ends coincide"));
                }
                c.positive(&format!("{key}.radius"), *radius)?;
                let (m, motion, active) = (
                    c.material(&format!("{key}.material"), material, &index)?,
                    wall_motion(&c, &key, rotate)?,
                    wall_active(&c, &key, active)?,
                );
                let base = name.clone().unwrap_or_else(|| format!("cylinder{n}"));
                for (s, shape) in capped_cylinder(a, b, *radius, caps.unwrap_or(true))
                    .into_iter()
                    .enumerate()
                {
                    walls.push(Wall {
                        name: format!("{base}.{}", ["mantle", "cap0", "cap1"][s]),
                        shape,
                        material: m,
                        motion: motion.clone(),
                        active,
                    });
                }
            }
            RawWall::Rectangle {
                name,
                centre,
                normal,
                u,
                half_extents,
                material,
                rotate,
                active,
            } => {
                let nrm = c.unit(&format!("{key}.normal"), *normal)?;
                let u = c.unit(&format!("{key}.u"), *u)?;
                if u.dot(&nrm).abs() > 1e-9 {
                    return Err(c.err(
                        format!("{key}.u"),
                        format!(
                            "= {u:?}: must be perpendicular to the normal (u . normal = {:e})",
                            u.dot(&nrm)
                        ),
                    ));
                }
                for (k, h) in half_extents.iter().enumerate() {
                    c.positive(&format!("{key}.half_extents[{k}]"), *h)?;
                }
                walls.push(Wall {
                    name: name.clone().unwrap_or_else(|| format!("rectangle{n}")),
                    shape: Shape::Rectangle(Rectangle {
                        centre: c.finite3(&format!("{key}.centre"), *centre)?,
                        normal: nrm,
                        u,
                        v: nrm.cross(&u),
                        half: *half_extents,
                    }),
                    material: c.material(&format!("{key}.material"), material, &index)?,
                    motion: wall_motion(&c, &key, rotate)?,
                    active: wall_active(&c, &key, active)?,
                });
            }
            RawWall::Vblender {
                name,
                apex,
                bisector,
                spread,
                half_angle,
                radius,
                length,
                material,
                rotate,
                active,
            } => {
                let apex = c.finite3(&format!("{key}.apex"), *apex)?;
                let bis = c.unit(&format!("{key}.bisector"), *bisector)?;
                let spr = c.unit(&format!("{key}.spread"), *spread)?;
                if bis.dot(&spr).abs() > 1e-9 {
                    return Err(c.err(
                        format!("{key}.spread"),
                        "must be perpendicular to the bisector",
                    ));
                }
                c.range(
                    &format!("{key}.half_angle"),
                    *half_angle,
                    1.0,
                    89.0,
                    "half-angle of the V in degrees, must be in [1, 89]",
                )?;
                c.positive(&format!("{key}.radius"), *radius)?;
                c.positive(&format!("{key}.length"), *length)?;
                let th = half_angle.to_radians();
                // Each cap must lie wholly on its own arm's side of the mirror plane.
                if length * th.sin() <= radius * th.cos() {
                    return Err(c.err(
                        format!("{key}.length"),
                        format!(
                            "= {length}: too short for radius {radius} at {half_angle} degrees \
                             (the caps would cross the mirror plane; need length > radius / tan(half_angle))"
                        ),
                    ));
                }
                let (m, motion, active) = (
                    c.material(&format!("{key}.material"), material, &index)?,
                    wall_motion(&c, &key, rotate)?,
                    wall_active(&c, &key, active)?,
                );
                let base = name.clone().unwrap_or_else(|| format!("vblender{n}"));
                for (s, shape) in vblender(apex, bis, spr, th, *radius, *length)
                    .into_iter()
                    .enumerate()
                {
                    walls.push(Wall {
                        name: format!("{base}.{}", ["arm_a", "arm_b", "cap_a", "cap_b"][s]),
                        shape,
                        material: m,
                        motion: motion.clone(),
                        active,
                    });
                }
            }
            RawWall::Box {
                name,
                min,
                max,
                material,
            } => {
                let (a, b) = (
                    c.finite3(&format!("{key}.min"), *min)?,
                    c.finite3(&format!("{key}.max"), *max)?,
                );
                if (0..3).any(|k| a[k] >= b[k]) {
                    return Err(c.err(key.clone(), "box min must be below max on every axis"));
                }
                let m = c.material(&format!("{key}.material"), material, &index)?;
                let base = name.clone().unwrap_or_else(|| format!("box{n}"));
                for (s, shape) in box_planes(a, b).into_iter().enumerate() {
                    walls.push(Wall {
                        name: format!("{base}.{}", ["x-", "x+", "y-", "y+", "z-", "z+"][s]),
                        shape,
                        material: m,
                        motion: Motion::Fixed,
                        active: (f64::NEG_INFINITY, f64::INFINITY),
                    });
                }
            }
        }
    }
    if walls.len() > u16::MAX as usize {
        return Err(c.err("walls", "too many walls"));
    }

    let seed = raw.seed.unwrap_or(1);
    let mass_of = |m: u16, r: f64| {
        materials[m as usize].density * 4.0 / 3.0 * std::f64::consts::PI * r * r * r
    };

    // Explicit particles: ids 0.., in file order.
    let mut particles = Vec::new();
    for (n, p) in raw.particles.iter().enumerate() {
        let key = format!("particles[{n}]");
        c.positive(&format!("{key}.radius"), p.radius)?;
        let m = c.material(&format!("{key}.material"), &p.material, &index)?;
        particles.push(ParticleState {
            id: n as u64,
            pos: c.finite3(&format!("{key}.position"), p.position)?,
            vel: c.finite3(&format!("{key}.velocity"), p.velocity.unwrap_or([0.0; 3]))?,
            omega: c.finite3(&format!("{key}.spin"), p.spin.unwrap_or([0.0; 3]))?,
            radius: p.radius,
            mass: mass_of(m, p.radius),
            material: m,
        });
    }
    check_overlaps(&c, &particles)?;

    // Insertion plans.
    let mut insertion = Vec::new();
    for (n, ins) in raw.insertion.iter().enumerate() {
        let key = format!("insertion[{n}]");
        let radius = match (ins.radius, ins.diameter, ins.radius_range) {
            (Some(r), None, None) => {
                c.positive(&format!("{key}.radius"), r)?;
                (r, r)
            }
            (None, Some(d), None) => {
                c.positive(&format!("{key}.diameter"), d)?;
                (0.5 * d, 0.5 * d)
            }
            (None, None, Some([a, b])) => {
                c.positive(&format!("{key}.radius_range"), a)?;
                if b.is_nan() || b < a {
                    return Err(c.err(
                        format!("{key}.radius_range"),
                        format!("= [{a}, {b}]: need lo <= hi"),
                    ));
                }
                (a, b)
            }
            _ => {
                return Err(c.err(
                    key.clone(),
                    "give exactly one of radius, diameter or radius_range",
                ))
            }
        };
        if ins.count == 0 {
            return Err(c.err(format!("{key}.count"), "must be at least 1"));
        }
        let per_batch = ins.per_batch.unwrap_or(ins.count);
        if per_batch == 0 {
            return Err(c.err(format!("{key}.per_batch"), "must be at least 1"));
        }
        let every = ins.every.unwrap_or(0.0);
        if per_batch < ins.count {
            c.positive(&format!("{key}.every"), every)?;
        }
        c.non_negative(&format!("{key}.first"), ins.first)?;
        let jitter = ins.jitter.unwrap_or(0.5);
        c.range(
            &format!("{key}.jitter"),
            jitter,
            0.0,
            1.0,
            "jitter must be in [0, 1]",
        )?;
        let (a, b) = (
            c.finite3(&format!("{key}.region.min"), ins.region.min)?,
            c.finite3(&format!("{key}.region.max"), ins.region.max)?,
        );
        if (0..3).any(|k| a[k] >= b[k]) {
            return Err(c.err(
                format!("{key}.region"),
                "min must be below max on every axis",
            ));
        }
        insertion.push(InsertionPlan {
            region: (a, b),
            count: ins.count,
            per_batch,
            first: ins.first,
            every,
            radius,
            material: c.material(&format!("{key}.material"), &ins.material, &index)?,
            velocity: c.finite3(&format!("{key}.velocity"), ins.velocity.unwrap_or([0.0; 3]))?,
            jitter,
            seed: seed.wrapping_add(n as u64 * 7919),
        });
    }
    if particles.is_empty() && insertion.is_empty() {
        return Err(c.err(
            "particles",
            "the scene has no particles: give [[particles]] or [[insertion]]",
        ));
    }

    let radii: Vec<f64> = particles
        .iter()
        .map(|p| p.radius)
        .chain(insertion.iter().flat_map(|i| [i.radius.0, i.radius.1]))
        .collect();
    let r_min = radii.iter().copied().fold(f64::INFINITY, f64::min);
    let r_max = radii.iter().copied().fold(0.0, f64::max);
    let skin = raw.neighbour.skin.unwrap_or(0.4 * r_max);
    c.positive("neighbour.skin", skin)?;

    // Fastest expected speed: initial velocities, free fall across the domain, wall surfaces.
    let height = (hi - lo).norm();
    let fall = (2.0 * gravity.norm() * height).sqrt();
    let v_init = particles
        .iter()
        .map(|p| p.vel.norm() + p.omega.norm() * p.radius)
        .chain(insertion.iter().map(|i| i.velocity.norm()))
        .fold(0.0, f64::max);
    let v_wall = walls
        .iter()
        .map(|w| w.max_surface_speed(height))
        .fold(0.0, f64::max);
    let v_expected = (v_init + fall + v_wall).max(1e-3);

    // Time-step limits over every material in use, at the smallest radius.
    let used: Vec<u16> = particles
        .iter()
        .map(|p| p.material)
        .chain(insertion.iter().map(|i| i.material))
        .collect();
    let mut rayleigh = f64::INFINITY;
    let mut hertz = f64::INFINITY;
    let mut impact_speed = v_expected;
    for &m in &used {
        let mat = &materials[m as usize];
        rayleigh = rayleigh.min(rayleigh_time(
            r_min,
            mat.density,
            mat.youngs_modulus,
            mat.poisson,
        ));
        let mass = mass_of(m, r_min);
        // Two particles can close at twice the fastest expected speed (head-on); a particle
        // meets a wall at that speed at most (wall motion is already in v_expected).
        let partners = used
            .iter()
            .map(|&o| (o, 0.5 * mass, 0.5 * r_min, 2.0 * v_expected))
            .chain(walls.iter().map(|w| (w.material, mass, r_min, v_expected)));
        for (o, m_eff, r_eff, v) in partners {
            let y = table.get(m, o).y_eff;
            let t = hertz_duration(m_eff, r_eff, y, v);
            if t < hertz {
                hertz = t;
                impact_speed = v;
            }
        }
    }
    let limits = StepLimits {
        rayleigh_s: rayleigh,
        hertz_s: hertz,
        impact_speed,
        rayleigh_fraction: StepLimits::RAYLEIGH_FRACTION,
        steps_per_contact: StepLimits::STEPS_PER_CONTACT,
    };
    let (dt, dt_key) = match raw.dt_rayleigh {
        Some(f) => (f * rayleigh, "dt_rayleigh"),
        None => (raw.dt.unwrap_or_default(), "dt"),
    };
    if !raw.allow_unsafe_dt {
        if let Some(msg) = limits.check(dt) {
            return Err(c.err(dt_key, msg));
        }
    }
    let max_speed = raw.safety.max_speed.unwrap_or(10.0 * v_expected);
    c.positive("safety.max_speed", max_speed)?;

    let every = raw.output.every.unwrap_or(raw.end_time / 100.0).max(dt);
    c.positive("output.every", every)?;
    let vtu_every = raw.output.vtu_every.unwrap_or(every);
    c.positive("output.vtu_every", vtu_every)?;

    // Energy bound: every particle moving at twice the fastest expected speed (four times the
    // energy the scene can supply); more means the integration created energy.
    let energy_per_mass = 0.5 * (2.0 * v_expected).powi(2);
    let phys = Physics {
        dt,
        gravity,
        skin,
        table,
        walls,
        max_speed,
        energy_per_mass,
        bounds: (lo, hi),
        max_radius: r_max,
    };
    let balance = resolve_balance(&c, &raw.balance, &phys)?;

    Ok(Scene {
        file: file.to_string(),
        name: raw.name.clone(),
        case,
        phys,
        balance,
        materials,
        particles,
        insertion,
        end_time: raw.end_time,
        seed,
        output: Output {
            every,
            vtu: raw.output.vtu,
            vtu_every,
            dir: raw
                .output
                .dir
                .clone()
                .unwrap_or_else(|| format!("out/{}", raw.name)),
        },
        limits,
        doc,
    })
}

/// A wall's `rotate = { point, axis, omega | rpm }`.
fn wall_motion(c: &Check, key: &str, rotate: &Option<RawRotation>) -> Result<Motion, ConfigError> {
    let Some(r) = rotate else {
        return Ok(Motion::Fixed);
    };
    let omega = match (r.omega, r.rpm) {
        (Some(w), None) => w,
        (None, Some(rpm)) => rpm * 2.0 * std::f64::consts::PI / 60.0,
        _ => {
            return Err(c.err(
                format!("{key}.rotate"),
                "give exactly one of omega (rad/s) or rpm",
            ))
        }
    };
    if !omega.is_finite() {
        return Err(c.err(format!("{key}.rotate"), "the rotation speed must be finite"));
    }
    let start = r.start.unwrap_or(0.0);
    c.non_negative(&format!("{key}.rotate.start"), start)?;
    Ok(Motion::Rotate {
        point: c.finite3(&format!("{key}.rotate.point"), r.point)?,
        axis: c.unit(&format!("{key}.rotate.axis"), r.axis)?,
        omega,
        start,
    })
}

/// A wall's `active = [on, off]` window (default: always).
fn wall_active(c: &Check, key: &str, active: &Option<[f64; 2]>) -> Result<(f64, f64), ConfigError> {
    match active {
        None => Ok((f64::NEG_INFINITY, f64::INFINITY)),
        Some([a, b]) if a < b => Ok((*a, *b)),
        Some(v) => Err(c.err(
            format!("{key}.active"),
            format!("= {v:?}: need [on, off] with on < off"),
        )),
    }
}

/// Explicit particles must not start overlapping: each pair is named in the error.
fn check_overlaps(c: &Check, ps: &[ParticleState]) -> Result<(), ConfigError> {
    if ps.len() < 2 {
        return Ok(());
    }
    let r_max = ps.iter().map(|p| p.radius).fold(0.0, f64::max);
    let cell = 2.0 * r_max;
    let key = |x: &V3| [0, 1, 2].map(|k| (x[k] / cell).floor() as i64);
    let mut map: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
    for (i, p) in ps.iter().enumerate() {
        map.entry(key(&p.pos)).or_default().push(i);
    }
    for (i, p) in ps.iter().enumerate() {
        let k = key(&p.pos);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    for &j in map
                        .get(&[k[0] + dx, k[1] + dy, k[2] + dz])
                        .map(|v| &v[..])
                        .unwrap_or(&[])
                    {
                        if j > i {
                            let d = (ps[j].pos - p.pos).norm();
                            if d < p.radius + ps[j].radius {
                                return Err(c.err(
                                    format!("particles[{j}]"),
                                    format!(
                                        "overlaps particles[{i}]: centres {d:.6e} m apart, radii sum {:.6e} m",
                                        p.radius + ps[j].radius
                                    ),
                                ));
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(())
}
