//! `spfc check FILE…`: validate agent files; one line per file, non-zero exit on any error.

use crate::config;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Agent configuration files to validate.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
}

pub fn run(a: Args) -> ExitCode {
    let mut bad = 0;
    for f in &a.files {
        let checked = config::load(f).and_then(|c| {
            let p = config::build_path(&c)?;
            let form = config::load_formation(&c, p.as_ref())?;
            Ok((c, p, form))
        });
        match checked {
            Ok((c, p, form)) => println!(
                "{}: ok (agent {}, {} path of {:.2} m{})",
                f.display(),
                c.agent.id,
                c.path.source,
                p.map_or(0.0, |p| p.length()),
                form.map(|f| format!(", formation {:?} of {}", f.name, f.members().len()))
                    .unwrap_or_default()
            ),
            Err(e) => {
                eprintln!("{e}");
                bad += 1;
            }
        }
    }
    if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}
