//! Where scenarios come from: the files shipped in `scenarios/` (built into every binary, so a
//! shipped name works from any directory and every process of a run reads the same text) or a
//! path given by the user.

use crate::scenario::{Scenario, ScenarioError};
use std::path::Path;
use thiserror::Error;

/// The shipped scenarios, by name, with their text.
pub const SHIPPED: [(&str, &str); 10] = [
    ("triangle", include_str!("../../scenarios/triangle.toml")),
    ("obstacles", include_str!("../../scenarios/obstacles.toml")),
    ("crossing", include_str!("../../scenarios/crossing.toml")),
    ("gusts", include_str!("../../scenarios/gusts.toml")),
    (
        "reconfigure",
        include_str!("../../scenarios/reconfigure.toml"),
    ),
    ("swarm9", include_str!("../../scenarios/swarm9.toml")),
    ("circuit", include_str!("../../scenarios/circuit.toml")),
    ("mixed", include_str!("../../scenarios/mixed.toml")),
    ("windy", include_str!("../../scenarios/windy.toml")),
    (
        "navigation",
        include_str!("../../scenarios/navigation.toml"),
    ),
];

/// The scenario `cargo run` flies with no argument.
pub const DEFAULT: &str = "triangle";

/// The shipped scenarios' names, comma-separated.
pub fn shipped_names() -> String {
    SHIPPED.map(|(n, _)| n).join(", ")
}

/// Why a scenario could not be loaded.
#[derive(Debug, Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// The path given.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Neither a file nor a shipped scenario.
    #[error("no scenario file or shipped scenario named '{0}' (shipped: {names})", names = shipped_names())]
    Unknown(String),
    /// The file is not a valid scenario.
    #[error(transparent)]
    Invalid(#[from] ScenarioError),
}

/// Loads `name_or_path`: a file if it names one (or looks like a path: it has a `/` or ends in
/// `.toml`), else a shipped scenario's name.
pub fn load(name_or_path: &str) -> Result<Scenario, LoadError> {
    let (text, file_name) = load_text(name_or_path)?;
    Ok(Scenario::from_toml_str(&text, &file_name)?)
}

/// The text of scenario `name_or_path` (found as [`load`] finds it) and the file name its errors
/// name: what a run's log keeps, to load the same scenario again.
pub fn load_text(name_or_path: &str) -> Result<(String, String), LoadError> {
    let path = Path::new(name_or_path);
    let looks_like_path = name_or_path.contains('/') || name_or_path.ends_with(".toml");
    if path.is_file() || looks_like_path {
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: name_or_path.to_string(),
            source,
        })?;
        return Ok((text, name_or_path.to_string()));
    }
    match SHIPPED.iter().find(|(n, _)| *n == name_or_path) {
        Some((n, text)) => Ok((text.to_string(), format!("scenarios/{n}.toml"))),
        None => Err(LoadError::Unknown(name_or_path.to_string())),
    }
}
