//! Scene files: geometry, materials, insertion, explicit particles, time step, end time,
//! balancing and output cadence. `raw` mirrors the TOML; `resolve` below checks it section by
//! section (`physics`, `materials`, `walls`, `insertion`, `balance`, `output`, sharing the
//! checks of `check`) into `Scene`, the validated, resolved form.

mod balance;
mod check;
mod insertion;
mod materials;
mod output;
mod physics;
mod raw;
mod walls;

pub use balance::{Balance, DEFAULT_ALPHA, DEFAULT_BETA, DEFAULT_PARTITIONER, DEFAULT_THRESHOLD};
pub use output::Output;

use super::{from_value, overrides, ConfigError};
use crate::cases::CaseKind;
use crate::dem::insertion::InsertionPlan;
use crate::dem::material::Material;
use crate::dem::particles::ParticleState;
use crate::dem::stability::{expected_speed, materials_in_use, radius_bounds, StepLimits};
use crate::dem::Physics;
use check::Check;
use raw::RawScene;
use std::path::Path;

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
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError::new(&file, "", format!("cannot read: {e}")))?;
    parse_scene(&file, &text, sets)
}

/// Parses scene text (`file` names it in errors).
pub fn parse_scene(file: &str, text: &str, sets: &[String]) -> Result<Scene, ConfigError> {
    let mut doc: toml::Value =
        toml::from_str(text).map_err(|e| ConfigError::new(file, "", e.to_string()))?;
    overrides::apply_all(file, &mut doc, sets)?;
    let raw: RawScene = from_value(file, doc.clone())?;
    resolve(file, raw, doc)
}

/// Checks every section in turn; the first bad value found is the error.
fn resolve(file: &str, raw: RawScene, doc: toml::Value) -> Result<Scene, ConfigError> {
    let c = Check { file };
    let step = physics::step_request(&c, &raw)?;
    c.non_negative("end_time", raw.end_time)?;
    let case = c.choice_or("case", raw.case.as_deref(), CaseKind::Generic)?;
    let (gravity, bounds) = physics::gravity_and_domain(&c, &raw)?;
    let (materials, index) = materials::resolve(&c, &raw.materials, raw.youngs_modulus_divisor)?;
    let table = physics::contact(&c, &raw.contact, &materials, &index)?;
    let walls = walls::resolve(&c, &raw.walls, &index)?;
    let seed = raw.seed.unwrap_or(1);
    let (particles, insertion) =
        insertion::resolve(&c, &raw.particles, &raw.insertion, &materials, &index, seed)?;

    let (r_min, r_max) = radius_bounds(&particles, &insertion);
    let skin = physics::skin(&c, &raw.neighbour, r_max)?;
    let v_expected = expected_speed(&particles, &insertion, gravity, bounds, &walls);
    let limits = StepLimits::of(
        r_min,
        &materials_in_use(&particles, &insertion),
        &materials,
        &table,
        &walls,
        v_expected,
    );
    let dt = physics::time_step(&c, step, &limits, raw.allow_unsafe_dt)?;
    let (max_speed, energy_per_mass) = physics::step_check_bounds(&c, &raw.safety, v_expected)?;
    let output = output::resolve(&c, &raw.output, &raw.name, raw.end_time, dt)?;
    let phys = Physics {
        dt,
        gravity,
        skin,
        table,
        walls,
        max_speed,
        energy_per_mass,
        bounds,
        max_radius: r_max,
    };
    let balance = balance::resolve(&c, &raw.balance, &phys)?;

    Ok(Scene {
        file: file.to_string(),
        name: raw.name,
        case,
        phys,
        balance,
        materials,
        particles,
        insertion,
        end_time: raw.end_time,
        seed,
        output,
        limits,
        doc,
    })
}

#[cfg(test)]
mod tests {
    use super::parse_scene;

    const FILE: &str = "packing-quick.toml";
    const SCENE: &str = include_str!("../../../experiments/scenes/packing-quick.toml");

    #[test]
    fn every_named_choice_refuses_an_unknown_name_with_the_allowed_ones() {
        for (set, key, expected) in [
            (
                "case=\"hopper\"",
                "case",
                "unknown case \"hopper\"; allowed: packing, generic, drum, silo, vblender",
            ),
            (
                "contact.tangential=\"sticky\"",
                "contact.tangential",
                "unknown tangential model \"sticky\"; allowed: history, none",
            ),
            (
                "balance.partitioner=\"zoltan\"",
                "balance.partitioner",
                "unknown partitioner \"zoltan\"; allowed: sfc-morton, sfc-hilbert, rcb, \
                 metis-kway, metis-recursive",
            ),
        ] {
            let e = parse_scene(FILE, SCENE, &[set.to_string()]).unwrap_err();
            assert_eq!((e.file.as_str(), e.key.as_str()), (FILE, key), "{e}");
            assert_eq!(e.message, expected);
        }
    }

    #[test]
    fn absent_choices_take_their_defaults() {
        use crate::balance::{Scheme, WeightModel};
        use crate::cases::CaseKind;
        use crate::dem::material::TangentialModel;
        let sc = parse_scene(FILE, SCENE, &[]).unwrap();
        assert_eq!(sc.case, CaseKind::Packing);
        assert_eq!(sc.balance.partitioner, super::DEFAULT_PARTITIONER);
        assert_eq!(sc.balance.weights.model, WeightModel::Linear);
        assert_eq!(sc.balance.scheme, Scheme::None);
        assert_eq!(sc.phys.table.tangential(), TangentialModel::History);
        let sc = parse_scene(FILE, SCENE, &["case=\"generic\"".to_string()]).unwrap();
        assert_eq!(sc.case, CaseKind::Generic);
    }
}
