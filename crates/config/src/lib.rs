//! Per-agent configuration (TOML). Every field has a unit and a default documented in
//! docs/reference/agent-file.md; [`load`] validates once and reports errors naming the file, the line,
//! the key, the bad value and what is allowed.

pub mod formation_file;
pub mod keys;
pub mod operator_number;
pub mod set;

mod defaults;
mod load;
mod schema;
mod validate;

pub use formation_file::{read_formation, read_formation_with};
pub use load::{build_path, load, load_formation, load_formation_with, load_with, parse};
pub use schema::*;

pub use spfc_core::input::{ConfigError, from_toml, line_of};

#[cfg(test)]
mod tests;
