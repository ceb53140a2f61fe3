//! The model files shipped inside the binary, so `gpebo design maglev` works anywhere.

/// `(name, file text)` of every bundled model.
pub const MODELS: &[(&str, &str)] = &[
    (
        "levine_marino",
        include_str!("../../models/levine_marino.toml"),
    ),
    ("bernard_7_1", include_str!("../../models/bernard_7_1.toml")),
    ("bernard_7_2", include_str!("../../models/bernard_7_2.toml")),
    ("remark4", include_str!("../../models/remark4.toml")),
    ("maglev", include_str!("../../models/maglev.toml")),
    ("pmsm", include_str!("../../models/pmsm.toml")),
    (
        "prismatic_robot",
        include_str!("../../models/prismatic_robot.toml"),
    ),
    (
        "prismatic_robot_hamiltonian",
        include_str!("../../models/prismatic_robot_hamiltonian.toml"),
    ),
    ("robotic_leg", include_str!("../../models/robotic_leg.toml")),
    (
        "pendulum_velocity",
        include_str!("../../models/pendulum_velocity.toml"),
    ),
    (
        "smib_flux_decay",
        include_str!("../../models/smib_flux_decay.toml"),
    ),
    ("sir", include_str!("../../models/sir.toml")),
];

/// The bundled model text for a name (`maglev` or `maglev.toml`).
pub fn find(name: &str) -> Option<(&'static str, &'static str)> {
    let stem = name.strip_suffix(".toml").unwrap_or(name);
    MODELS.iter().copied().find(|(n, _)| *n == stem)
}

/// The bundled model `name` (`maglev` or `maglev.toml`), parsed; `None` when there is none.
pub fn load(name: &str) -> Option<Result<super::Model, crate::diagnostics::InputError>> {
    let (name, text) = find(name)?;
    Some(super::parse_model(
        &format!("<bundled>/{name}.toml"),
        std::sync::Arc::new(text.to_string()),
    ))
}
