//! Per-agent configuration (TOML). Every field has a unit and a default documented in
//! docs/reference/agent-file.md; [`load`] validates once and reports errors naming the file, the line,
//! the key, the bad value and what is allowed.

pub mod formation_file;
pub mod keys;
pub mod operator_number;

mod defaults;
mod load;
mod schema;
mod validate;

pub use formation_file::read_formation;
pub use load::{build_path, load, load_formation, parse};
pub use schema::*;

pub use spfc_core::input::{ConfigError, from_toml, line_of};

#[cfg(test)]
mod tests;
