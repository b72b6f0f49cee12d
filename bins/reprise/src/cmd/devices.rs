//! `reprise devices`: what a technician runs first — list the devices this computer reaches and
//! check each one safely (motors off).

use anyhow::Result;
use reprise_cell::bringup::{encoder_reset_prompts, simulated_devices, survey, Found};
use reprise_hal::DeviceInfo;
use std::path::PathBuf;

/// Which backend to look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The PHANToMs on this computer, through the OpenHaptics HD library.
    Openhaptics,
    /// The simulated devices (their figures).
    Sim,
}

/// List the devices and check each: `reprise devices --config cell.toml`.
///
/// For OpenHaptics, opens each device of the cell file (`[master]`/`[slave]` with
/// `backend = "openhaptics"`), or each `--name`, or the default device, with its motors off;
/// prints its model, serial number, DOF, calibration style and state, peak and continuous force,
/// workspace, stiffness and damping limits and motor temperatures; watches its servo loop for
/// `--check-s` seconds and reports the rate and any HD error; closes it. Exits with an error when
/// a device is missing or its check fails.
///
/// Example: `reprise devices --config cell.toml --json`
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Backend.
    #[arg(long, value_enum, default_value_t = Backend::Openhaptics)]
    pub backend: Backend,
    /// Cell configuration: its OpenHaptics devices and their `[master.hd]`/`[slave.hd]` settings.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A device name to probe (Touch Setup / PHANToM Configuration); repeatable. Default: the
    /// cell's devices, else the default device.
    #[arg(long = "name", value_name = "NAME")]
    pub names: Vec<String>,
    /// How long to watch each servo loop, s.
    #[arg(long, default_value_t = 1.0)]
    pub check_s: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `reprise devices`.
pub fn run(args: Args) -> Result<()> {
    let cfg = super::load_config(args.config.as_deref())?;
    if args.backend == Backend::Sim {
        let infos = simulated_devices();
        if args.json {
            println!("{}", serde_json::to_string_pretty(&infos)?);
        } else {
            for i in &infos {
                print_info("", i);
            }
        }
        return Ok(());
    }
    super::confirm_encoder_reset(&encoder_reset_prompts(&cfg))?;
    let found = survey(&cfg, &args.names, args.check_s);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&found)?);
    } else {
        for f in &found {
            print_found(f);
        }
    }
    let bad: Vec<String> = found
        .iter()
        .filter(|f| !f.ok())
        .map(|f| format!("{:?}", f.name))
        .collect();
    if !bad.is_empty() {
        anyhow::bail!("check failed for {}", bad.join(", "));
    }
    Ok(())
}

fn v3(v: &reprise_hal::Vec3, scale: f64) -> String {
    format!(
        "({:.1}, {:.1}, {:.1})",
        v.x * scale,
        v.y * scale,
        v.z * scale
    )
}

fn print_info(indent: &str, i: &DeviceInfo) {
    println!(
        "{indent}{} ({:?}, {:?}, backend {}){}",
        if i.name.is_empty() {
            "default device"
        } else {
            &i.name
        },
        i.model,
        i.role,
        i.backend,
        if i.serial.is_empty() {
            String::new()
        } else {
            format!(", serial {}", i.serial)
        }
    );
    println!(
        "{indent}  force: peak {:.2} N, continuous {:.2} N; limits: {:.0} N/m, {:.1} N·s/m; servo {:.0} Hz",
        i.peak_force_n,
        i.continuous_force_n,
        i.max_stiffness_n_per_m,
        i.max_damping_ns_per_m,
        i.servo_rate_hz
    );
    println!(
        "{indent}  workspace: {} to {} mm{}",
        v3(&i.workspace_min_m, 1e3),
        v3(&i.workspace_max_m, 1e3),
        if i.has_gimbal { ", gimbal sensed" } else { "" }
    );
}

fn print_found(f: &Found) {
    let who = match (f.role, f.name.as_str()) {
        (Some(r), "") => format!("[{r}] default device"),
        (Some(r), n) => format!("[{r}] {n:?}"),
        (None, "") => "default device".to_owned(),
        (None, n) => format!("{n:?}"),
    };
    let Some(p) = &f.probe else {
        println!("{who}: NOT FOUND: {}", f.error.as_deref().unwrap_or("?"));
        return;
    };
    let r = &p.report;
    println!(
        "{who}: {} — model {:?}, serial {:?}, {} input / {} output DOF, library {}",
        if p.ok() { "OK" } else { "CHECK FAILED" },
        r.model,
        r.serial,
        r.input_dof,
        r.output_dof,
        r.library.display()
    );
    println!(
        "  calibration: styles [{}], state {}{}",
        r.calibration_styles.join(", "),
        r.calibration_state,
        if r.encoder_reset_done {
            " (encoders reset at open)"
        } else {
            ""
        }
    );
    print_info("  ", &r.info);
    let temps: Vec<String> = r
        .motor_temperature
        .iter()
        .map(|t| format!("{t:.2}"))
        .collect();
    println!(
        "  motor temperature: [{}] (0 ambient, 1 overheated); thermal budget used {:.0} %",
        temps.join(", "),
        r.thermal_used * 100.0
    );
    println!(
        "  servo: {} ticks in {:.2} s = {:.0} Hz; HD error: {}",
        p.servo_ticks,
        p.check_s,
        p.servo_rate_hz,
        p.hd_error.as_deref().unwrap_or("none")
    );
    for w in &r.warnings {
        println!("  warning: {w}");
    }
}
