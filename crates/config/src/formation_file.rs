//! Reading a formation file: the table (parsed and validated by `spfc_core::formation`) and
//! the key files it names, relative to it.

use spfc_core::formation::Formation;
use spfc_core::formation::table::key_files;
use spfc_core::input::{ConfigError, line_of};
use std::path::Path as FsPath;

/// Read a formation file and its key file (relative to it), and validate the table.
pub fn read_formation(file: &FsPath) -> Result<Formation, ConfigError> {
    read_formation_with(file, &[])
}

/// [`read_formation`] with `--set formation_file.KEY=VALUE` overrides laid over the file
/// (checked as the file is, [`crate::set::parse_with`]).
pub fn read_formation_with(
    file: &FsPath,
    settings: &[crate::set::Setting],
) -> Result<Formation, ConfigError> {
    let name = file.display().to_string();
    let text = read(&name, file)?;
    crate::set::parse_with(&name, &text, settings, |name, text| {
        parse_formation(file, name, text)
    })
}

fn parse_formation(file: &FsPath, name: &str, text: &str) -> Result<Formation, ConfigError> {
    let name = name.to_string();
    let table = key_files(&name, text)?;
    let dir = file.parent().unwrap_or(FsPath::new("")).to_path_buf();
    let key_err = |k: &str, value: &str, e: crate::keys::KeyFileError| ConfigError {
        file: name.clone(),
        line: line_of(text, &[k]),
        key: k.into(),
        value: format!("{value:?}"),
        allowed: e.to_string(),
    };
    let key = crate::keys::group_key(&dir.join(&table.key_file), table.test_keys)
        .map_err(|e| key_err("key_file", &table.key_file, e))?;
    let Some(station) = table.station_key.clone() else {
        return Err(ConfigError {
            file: name.clone(),
            line: None,
            key: "station_key".into(),
            value: "(missing)".into(),
            allowed: "the operator station's public key file, e.g. station_key = \"station.pub\" \
                      (`spfc keygen --formation DIR` writes it)"
                .into(),
        });
    };
    let operator = crate::keys::operator_key(&dir.join(&station), table.test_keys)
        .map_err(|e| key_err("station_key", &station, e))?;
    let mut stop_keys = Vec::with_capacity(table.stop_keys.len());
    for file in &table.stop_keys {
        let k = crate::keys::operator_key(&dir.join(file), table.test_keys)
            .map_err(|e| key_err("stop_keys", file, e))?;
        if k == operator {
            return Err(ConfigError {
                file: name.clone(),
                line: line_of(text, &["stop_keys"]),
                key: "stop_keys".into(),
                value: format!("{file:?}"),
                allowed: "a key of its own (`spfc keygen --formation DIR --stop-key NAME`): this \
                          is the station's public key, which may already do everything"
                    .into(),
            });
        }
        stop_keys.push(k);
    }
    let mut f = Formation::parse(&name, text, key)?;
    f.operator = operator;
    f.stop_keys = stop_keys;
    f.station_key_file = dir.join(&station);
    f.dir = dir;
    Ok(f)
}

fn read(name: &str, file: &FsPath) -> Result<String, ConfigError> {
    std::fs::read_to_string(file).map_err(|e| ConfigError {
        file: name.into(),
        line: None,
        key: "(file)".into(),
        value: String::new(),
        allowed: format!("a readable file ({e})"),
    })
}
