//! The Zenoh session's configuration, taken as rmw_zenoh takes it (rmw_zenoh README,
//! "Configuration"): a config file (`--zenoh-config FILE`, else `ZENOH_SESSION_CONFIG_URI`),
//! else rmw_zenoh's session defaults (peer mode, connect to a router at `tcp/localhost:7447`,
//! listen on `tcp/localhost:0`, multicast scouting off); then `--mode` and `--connect`; then
//! `ZENOH_CONFIG_OVERRIDE="path=value;…"` (JSON5 values), which rmw_zenoh applies last.

use std::path::Path;

/// What the command line says about the session.
#[derive(Debug, Clone, Default)]
pub struct SessionArgs {
    pub file: Option<std::path::PathBuf>,
    /// `peer` or `client`.
    pub mode: Option<String>,
    /// Zenoh endpoints (`tcp/HOST:PORT`) to connect to.
    pub connect: Vec<String>,
    /// Endpoints to listen on; empty: rmw_zenoh's `tcp/localhost:0` in peer mode.
    pub listen: Vec<String>,
}

/// The environment variables read (passed in, so tests need not touch the process's).
#[derive(Debug, Clone, Default)]
pub struct Env {
    pub session_config_uri: Option<String>,
    pub config_override: Option<String>,
}

impl Env {
    pub fn from_process() -> Env {
        Env {
            session_config_uri: std::env::var("ZENOH_SESSION_CONFIG_URI").ok(),
            config_override: std::env::var("ZENOH_CONFIG_OVERRIDE").ok(),
        }
    }
}

fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "[]".into())
}

/// The session's configuration, or an error naming the file, key or value and what is allowed.
pub fn session_config(a: &SessionArgs, env: &Env) -> Result<zenoh::Config, String> {
    let file = a
        .file
        .clone()
        .or_else(|| env.session_config_uri.as_ref().map(Into::into));
    let mut c = match &file {
        Some(f) => zenoh::Config::from_file(Path::new(f))
            .map_err(|e| format!("zenoh config {}: {e}", f.display()))?,
        None => {
            let mut c = zenoh::Config::default();
            for (k, v) in [
                ("mode", "\"peer\""),
                ("connect/endpoints", "[\"tcp/localhost:7447\"]"),
                ("listen/endpoints", "[\"tcp/localhost:0\"]"),
                ("scouting/multicast/enabled", "false"),
            ] {
                c.insert_json5(k, v)
                    .map_err(|e| format!("zenoh config {k}: {e}"))?;
            }
            c
        }
    };
    if let Some(m) = &a.mode {
        if m != "peer" && m != "client" {
            return Err(format!("--mode {m}: allowed peer or client"));
        }
        c.insert_json5("mode", &format!("\"{m}\""))
            .map_err(|e| format!("--mode {m}: {e}"))?;
        if m == "client" && a.listen.is_empty() && file.is_none() {
            // A client does not listen: everything goes through its router.
            c.insert_json5("listen/endpoints", "[]")
                .map_err(|e| format!("--mode client: {e}"))?;
        }
    }
    for e in &a.connect {
        if !e.contains('/') {
            return Err(format!(
                "--connect {e}: expected a Zenoh endpoint such as tcp/192.168.1.10:7447"
            ));
        }
    }
    if !a.connect.is_empty() {
        c.insert_json5("connect/endpoints", &json_list(&a.connect))
            .map_err(|e| format!("--connect {}: {e}", a.connect.join(",")))?;
    }
    if !a.listen.is_empty() {
        c.insert_json5("listen/endpoints", &json_list(&a.listen))
            .map_err(|e| format!("--listen {}: {e}", a.listen.join(",")))?;
    }
    if let Some(o) = &env.config_override {
        for item in o.split(';').map(str::trim).filter(|s| !s.is_empty()) {
            let Some((k, v)) = item.split_once('=') else {
                return Err(format!(
                    "ZENOH_CONFIG_OVERRIDE: {item:?}: expected path=value (JSON5), e.g. \
                     mode=\"client\";connect/endpoints=[\"tcp/10.0.0.2:7447\"]"
                ));
            };
            c.insert_json5(k.trim(), v.trim())
                .map_err(|e| format!("ZENOH_CONFIG_OVERRIDE: {k} = {v}: {e}"))?;
        }
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(c: &zenoh::Config, k: &str) -> String {
        c.get_json(k).unwrap()
    }

    #[test]
    fn defaults_are_rmw_zenohs_then_flags_then_the_override() {
        let c = session_config(&SessionArgs::default(), &Env::default()).unwrap();
        assert_eq!(get(&c, "mode"), "\"peer\"");
        assert!(get(&c, "connect/endpoints").contains("tcp/localhost:7447"));
        assert_eq!(get(&c, "scouting/multicast/enabled"), "false");
        let a = SessionArgs {
            mode: Some("client".into()),
            connect: vec!["tcp/127.0.0.1:7500".into()],
            ..Default::default()
        };
        let c = session_config(&a, &Env::default()).unwrap();
        assert_eq!(get(&c, "mode"), "\"client\"");
        assert!(get(&c, "connect/endpoints").contains("tcp/127.0.0.1:7500"));
        let env = Env {
            config_override: Some(
                "mode=\"peer\"; connect/endpoints=[\"tcp/10.0.0.2:7447\"]".into(),
            ),
            ..Default::default()
        };
        let c = session_config(&a, &env).unwrap();
        assert_eq!(get(&c, "mode"), "\"peer\"");
        assert!(get(&c, "connect/endpoints").contains("tcp/10.0.0.2:7447"));
        for (a, env, says) in [
            (
                SessionArgs {
                    mode: Some("router".into()),
                    ..Default::default()
                },
                Env::default(),
                "allowed peer or client",
            ),
            (
                SessionArgs {
                    connect: vec!["10.0.0.2:7447".into()],
                    ..Default::default()
                },
                Env::default(),
                "tcp/192.168.1.10:7447",
            ),
            (
                SessionArgs::default(),
                Env {
                    config_override: Some("mode".into()),
                    ..Default::default()
                },
                "expected path=value",
            ),
            (
                SessionArgs::default(),
                Env {
                    session_config_uri: Some("/nonexistent/z.json5".into()),
                    ..Default::default()
                },
                "/nonexistent/z.json5",
            ),
        ] {
            let e = session_config(&a, &env).unwrap_err();
            assert!(e.contains(says), "{e}");
        }
    }
}
