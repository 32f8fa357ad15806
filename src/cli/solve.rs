//! `spfc solve`: MPC instances as JSON lines on stdin, one result line each on stdout.
//!
//! In (one object per line; `params` and each of its fields optional, defaulting to
//! [`MpcParams::default`], the thesis's values; `id` optional, echoed back):
//!
//! ```text
//! {"kappa":[0,0,2,2,2],"ey":0.1,"epsi":0,"v_prev":0.2,"w_prev":0,"sdot_ref":0.2,"ey_ref":0,
//!  "params":{"np":5,"nc":5,"ds":0.1,"w_ey":100,"w_epsi":5,"w_sdot":2,"w_du":1,
//!            "v_min":0.01,"v_max":1.0,"w_min":-0.5,"w_max":0.5}}
//! ```
//!
//! `params` also takes `wheel_base`, `wheel_speed_max`, `accel_max`, `yaw_accel_max` (number or
//! null), `period`, `sdot_min`, `max_iterations`, `tolerance` and `qp_solver` (`"active_set"`,
//! the default, or `"clarabel"`). `kappa` must hold exactly
//! `np` values.
//!
//! Out, in input order:
//!
//! ```text
//! {"v":..,"w":..,"u":[[v0,w0],..],"cost":..,"status":"solved","iterations":..,"solve_us":..,
//!  "objective":..,"guess_cost":..,"plan":"optimized","qp_iterations":..,
//!  "predicted":[[e_y,e_psi,sdot],..]}
//! ```
//!
//! `cost` is the thesis's exact discrete cost of `u` (docs/concepts/method.md §5, heading wrapped), so it
//! can be compared with any other solver's plan for the same instance; `objective` is the
//! optimizer's (unwrapped) cost. Non-finite numbers print as `null`. A line that cannot be
//! used gives `{"line":n,"field":"params.w_ey","error":"..."}` and the next line is read.
//! Each instance is solved from scratch unless `--warm` is given. Exit status 0, or 1 when
//! some line gave an error.

use serde::Serialize;
use serde_json::{Map, Value};
use spfc_core::mpc::{Mpc, MpcError, MpcInput, MpcParams, MpcSolution, Plan};
use std::io::{BufRead, Write};
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Warm-start each instance from the previous line's plan (replaying a recorded run)
    /// instead of solving every line from scratch.
    #[arg(long)]
    pub warm: bool,
}

pub fn run(args: Args) -> ExitCode {
    let stdin = std::io::stdin();
    let stdout = std::io::stdout();
    match serve(stdin.lock(), stdout.lock(), args.warm) {
        Ok(0) => ExitCode::SUCCESS,
        Ok(_) => ExitCode::from(1),
        Err(e) => {
            eprintln!("spfc solve: {e}");
            ExitCode::from(1)
        }
    }
}

/// Reads instances from `input` until EOF and writes one line per instance to `output`;
/// returns the number of error lines. Fails only on I/O errors.
pub fn serve(
    mut input: impl BufRead,
    mut output: impl Write,
    warm: bool,
) -> std::io::Result<usize> {
    let mut solver: Option<Mpc> = None;
    let mut errors = 0;
    let mut buf = Vec::new();
    let mut line_no = 0;
    loop {
        buf.clear();
        if input.read_until(b'\n', &mut buf)? == 0 {
            break;
        }
        line_no += 1;
        if buf.iter().all(|b| b.is_ascii_whitespace()) {
            continue;
        }
        let reply = match handle(&buf, &mut solver, warm) {
            Ok(out) => serde_json::to_string(&out),
            Err(e) => {
                errors += 1;
                serde_json::to_string(&ErrorLine {
                    line: line_no,
                    field: e.field,
                    error: e.message,
                })
            }
        }
        .map_err(std::io::Error::other)?;
        writeln!(output, "{reply}")?;
        output.flush()?;
    }
    Ok(errors)
}

/// What was wrong with a line.
#[derive(Debug, PartialEq)]
struct LineError {
    /// The offending field, dotted (`params.w_ey`), or `None` when the line is not JSON.
    field: Option<String>,
    message: String,
}

impl LineError {
    fn field(field: &str, message: impl Into<String>) -> Self {
        LineError {
            field: Some(field.to_string()),
            message: format!("{field}: {}", message.into()),
        }
    }
}

#[derive(Serialize)]
struct ErrorLine {
    line: usize,
    field: Option<String>,
    error: String,
}

#[derive(Serialize)]
struct OutLine {
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<Value>,
    v: f64,
    w: f64,
    u: Vec<[f64; 2]>,
    cost: f64,
    status: &'static str,
    iterations: usize,
    solve_us: f64,
    objective: f64,
    guess_cost: f64,
    plan: &'static str,
    qp_iterations: u32,
    predicted: Vec<[f64; 3]>,
}

/// One parsed line.
#[derive(Debug)]
struct Instance {
    id: Option<Value>,
    kappa: Vec<f64>,
    ey: f64,
    epsi: f64,
    v_prev: f64,
    w_prev: f64,
    sdot_ref: f64,
    ey_ref: f64,
    params: MpcParams,
}

fn handle(line: &[u8], solver: &mut Option<Mpc>, warm: bool) -> Result<OutLine, LineError> {
    let inst = parse(line)?;
    // one controller per distinct parameter set, rebuilt only when the parameters change
    let mpc = match solver.take_if(|m| *m.params() == inst.params) {
        Some(m) => solver.insert(m),
        None => solver.insert(Mpc::new(inst.params.clone()).map_err(param_error)?),
    };
    if !warm {
        mpc.reset();
    }
    let input = MpcInput {
        kappa: &inst.kappa,
        ey: inst.ey,
        epsi: inst.epsi,
        v_prev: inst.v_prev,
        w_prev: inst.w_prev,
        sdot_ref: inst.sdot_ref,
        sdot_ref_profile: &[],
        ey_ref: inst.ey_ref,
    };
    let t = Instant::now();
    let sol = mpc.solve(&input);
    let solve_us = t.elapsed().as_secs_f64() * 1e6;
    Ok(out_line(inst.id, sol, solve_us))
}

fn out_line(id: Option<Value>, s: &MpcSolution, solve_us: f64) -> OutLine {
    OutLine {
        id,
        v: s.v,
        w: s.w,
        u: s.inputs.iter().map(|&(v, w)| [v, w]).collect(),
        cost: s.cost,
        status: s.status.as_str(),
        iterations: s.iterations,
        solve_us: (solve_us * 10.0).round() / 10.0,
        objective: s.objective,
        guess_cost: s.guess_cost,
        plan: match s.plan {
            Plan::Optimized => "optimized",
            Plan::Shifted => "shifted",
            Plan::Stop => "stop",
        },
        qp_iterations: s.qp_iterations,
        predicted: s
            .predicted
            .iter()
            .map(|p| [p.e_y, p.e_psi, p.sdot])
            .collect(),
    }
}

fn param_error(e: MpcError) -> LineError {
    match e {
        MpcError::InvalidParam {
            field,
            value,
            allowed,
        } => LineError::field(
            &format!("params.{field}"),
            format!("{value} is not allowed: must be {allowed}"),
        ),
        MpcError::Solver(m) => LineError {
            field: None,
            message: format!("QP set-up failed: {m}"),
        },
    }
}

const TOP_FIELDS: [&str; 9] = [
    "id", "kappa", "ey", "epsi", "v_prev", "w_prev", "sdot_ref", "ey_ref", "params",
];

fn parse(line: &[u8]) -> Result<Instance, LineError> {
    let value: Value = serde_json::from_slice(line).map_err(|e| LineError {
        field: None,
        message: format!("not JSON: {e}"),
    })?;
    let Value::Object(obj) = value else {
        return Err(LineError {
            field: None,
            message: "expected a JSON object".into(),
        });
    };
    if let Some(k) = obj.keys().find(|k| !TOP_FIELDS.contains(&k.as_str())) {
        return Err(LineError::field(
            k,
            format!("unknown field (known: {})", TOP_FIELDS.join(", ")),
        ));
    }
    let params = match obj.get("params") {
        None | Some(Value::Null) => MpcParams::default(),
        Some(Value::Object(p)) => parse_params(p)?,
        Some(_) => return Err(LineError::field("params", "expected an object")),
    };
    let kappa = match obj.get("kappa") {
        Some(Value::Array(a)) => a
            .iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_f64()
                    .ok_or_else(|| LineError::field(&format!("kappa[{i}]"), "expected a number"))
            })
            .collect::<Result<Vec<f64>, _>>()?,
        Some(_) => return Err(LineError::field("kappa", "expected an array of numbers")),
        None => return Err(LineError::field("kappa", "missing")),
    };
    if kappa.len() != params.np {
        return Err(LineError::field(
            "kappa",
            format!("expected np = {} values, got {}", params.np, kappa.len()),
        ));
    }
    let num = |k: &str| number(&obj, k, k)?.ok_or_else(|| LineError::field(k, "missing"));
    Ok(Instance {
        id: obj.get("id").cloned(),
        ey: num("ey")?,
        epsi: num("epsi")?,
        v_prev: num("v_prev")?,
        w_prev: num("w_prev")?,
        sdot_ref: num("sdot_ref")?,
        ey_ref: num("ey_ref")?,
        kappa,
        params,
    })
}

/// `obj[key]` as a number: `Ok(None)` when absent, an error naming `name` when not a number.
fn number(obj: &Map<String, Value>, key: &str, name: &str) -> Result<Option<f64>, LineError> {
    match obj.get(key) {
        None => Ok(None),
        Some(v) => v
            .as_f64()
            .map(Some)
            .ok_or_else(|| LineError::field(name, format!("expected a number, got {v}"))),
    }
}

fn parse_params(p: &Map<String, Value>) -> Result<MpcParams, LineError> {
    let mut out = MpcParams::default();
    for (key, value) in p {
        let name = format!("params.{key}");
        let f = || number(p, key, &name).map(|v| v.unwrap_or(f64::NAN));
        let opt = || match value {
            Value::Null => Ok(None),
            _ => f().map(Some),
        };
        let int = || match value.as_u64() {
            Some(n) => usize::try_from(n).map_err(|_| LineError::field(&name, "too large")),
            None => Err(LineError::field(
                &name,
                format!("expected a non-negative integer, got {value}"),
            )),
        };
        match key.as_str() {
            "np" => out.np = int()?,
            "nc" => out.nc = int()?,
            "ds" => out.ds = f()?,
            "w_ey" => out.w_ey = f()?,
            "w_epsi" => out.w_epsi = f()?,
            "w_sdot" => out.w_sdot = f()?,
            "w_du" => out.w_du = f()?,
            "v_min" => out.v_min = f()?,
            "v_max" => out.v_max = f()?,
            "w_min" => out.w_min = f()?,
            "w_max" => out.w_max = f()?,
            "wheel_base" => out.wheel_base = f()?,
            "wheel_speed_max" => out.wheel_speed_max = opt()?,
            "accel_max" => out.accel_max = opt()?,
            "yaw_accel_max" => out.yaw_accel_max = opt()?,
            "period" => out.period = f()?,
            "sdot_min" => out.sdot_min = f()?,
            "max_iterations" => out.max_iterations = int()?,
            "tolerance" => out.tolerance = f()?,
            "qp_solver" => {
                out.qp_solver = match value.as_str() {
                    Some("active_set") => spfc_core::mpc::QpSolver::ActiveSet,
                    Some("clarabel") => spfc_core::mpc::QpSolver::Clarabel,
                    _ => {
                        return Err(LineError::field(
                            &name,
                            format!("expected \"active_set\" or \"clarabel\", got {value}"),
                        ));
                    }
                }
            }
            _ => return Err(LineError::field(&name, "unknown parameter")),
        }
    }
    out.validate().map_err(param_error)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"kappa":[0,0,0,0,0],"ey":0.1,"epsi":0,"v_prev":0.2,"w_prev":0,"sdot_ref":0.2,"ey_ref":0}"#;

    fn run_lines(input: &str) -> (Vec<Value>, usize) {
        let mut out = Vec::new();
        let errors = serve(input.as_bytes(), &mut out, false).unwrap();
        let lines = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (lines, errors)
    }

    #[test]
    fn solves_a_line_and_reports_the_thesis_cost() {
        let (out, errors) = run_lines(&format!("{GOOD}\n"));
        assert_eq!(errors, 0);
        let o = &out[0];
        assert_eq!(o["status"], "solved");
        assert_eq!(o["u"].as_array().unwrap().len(), 5);
        assert!(
            o["w"].as_f64().unwrap() < 0.0,
            "turns towards the path: {o}"
        );
        // the reported cost is thesis_cost of the reported inputs
        let u: Vec<(f64, f64)> = o["u"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
            .collect();
        let input = MpcInput {
            kappa: &[0.0; 5],
            ey: 0.1,
            epsi: 0.0,
            v_prev: 0.2,
            w_prev: 0.0,
            sdot_ref: 0.2,
            sdot_ref_profile: &[],
            ey_ref: 0.0,
        };
        let j = spfc_core::mpc::thesis_cost(&MpcParams::default(), &input, &u);
        assert!((o["cost"].as_f64().unwrap() - j).abs() < 1e-12);
    }

    #[test]
    fn malformed_lines_name_the_field_and_the_next_line_is_solved() {
        let bad_weight = GOOD.replace(r#""ey_ref":0}"#, r#""ey_ref":0,"params":{"w_ey":"x"}}"#);
        let bad_range = GOOD.replace(r#""ey_ref":0}"#, r#""ey_ref":0,"params":{"ds":-1}}"#);
        let short = GOOD.replace("[0,0,0,0,0]", "[0,0,0]");
        let missing = GOOD.replace(r#""ey":0.1,"#, "");
        let typo = GOOD.replace(r#""ey_ref":0}"#, r#""ey_ref":0,"params":{"wey":1}}"#);
        let input = [
            bad_weight.as_str(),
            "{not json",
            bad_range.as_str(),
            short.as_str(),
            missing.as_str(),
            typo.as_str(),
            "",
            GOOD,
        ]
        .join("\n");
        let (out, errors) = run_lines(&input);
        assert_eq!(errors, 6);
        let fields: Vec<&Value> = out.iter().map(|o| &o["field"]).collect();
        assert_eq!(fields[0], "params.w_ey");
        assert_eq!(fields[1], &Value::Null);
        assert_eq!(fields[2], "params.ds");
        assert_eq!(fields[3], "kappa");
        assert_eq!(fields[4], "ey");
        assert_eq!(fields[5], "params.wey");
        assert_eq!(out[0]["line"], 1);
        assert!(
            out[2]["error"].as_str().unwrap().contains("> 0"),
            "{}",
            out[2]
        );
        // the blank line is skipped, the good one solved
        assert_eq!(out.len(), 7);
        assert_eq!(out[6]["status"], "solved");
    }

    #[test]
    fn params_override_the_thesis_defaults() {
        let line = r#"{"id":"a7","kappa":[0,0],"ey":0,"epsi":0,"v_prev":0.3,"w_prev":0,"sdot_ref":0.3,"ey_ref":0,"params":{"np":2,"nc":1,"wheel_speed_max":0.5,"accel_max":null}}"#;
        let (out, errors) = run_lines(line);
        assert_eq!(errors, 0, "{:?}", out);
        assert_eq!(out[0]["id"], "a7");
        assert_eq!(out[0]["u"].as_array().unwrap().len(), 1);
        assert!((out[0]["v"].as_f64().unwrap() - 0.3).abs() < 1e-6);
    }

    #[test]
    fn either_qp_solver_can_be_chosen_and_they_agree() {
        let with = |solver: &str| {
            GOOD.replace(
                r#""ey_ref":0}"#,
                &format!(r#""ey_ref":0,"params":{{"qp_solver":{solver}}}}}"#),
            )
        };
        let input = [
            with(r#""active_set""#),
            with(r#""clarabel""#),
            with(r#""simplex""#),
        ]
        .join("\n");
        let (out, errors) = run_lines(&input);
        assert_eq!(errors, 1);
        assert_eq!(out[2]["field"], "params.qp_solver");
        let (a, b) = (
            out[0]["objective"].as_f64().unwrap(),
            out[1]["objective"].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= 1e-6 * a.abs().max(1e-9), "{a} vs {b}");
    }
}
