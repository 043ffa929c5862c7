//! `[materials.NAME]`: each material's constants checked, Young's modulus divided by
//! `youngs_modulus_divisor`, and the name-to-index map every other section looks materials up
//! in.

use super::check::Check;
use super::raw::RawMaterial;
use crate::config::ConfigError;
use crate::dem::material::Material;
use std::collections::BTreeMap;

/// The materials, indexed in name order (deterministic), with the index of each name.
pub(super) fn resolve(
    c: &Check,
    raw: &BTreeMap<String, RawMaterial>,
    youngs_modulus_divisor: Option<f64>,
) -> Result<(Vec<Material>, BTreeMap<String, u16>), ConfigError> {
    let y_divisor = youngs_modulus_divisor.unwrap_or(1.0);
    c.positive("youngs_modulus_divisor", y_divisor)?;
    if raw.is_empty() {
        return Err(c.err("materials", "at least one material is needed"));
    }
    let mut index = BTreeMap::new();
    let mut materials = Vec::new();
    for (name, m) in raw {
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
    Ok((materials, index))
}
