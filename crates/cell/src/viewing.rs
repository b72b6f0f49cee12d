//! What the cell gives a viewer: the plate of `[simulation.world]` to draw, the skill to follow,
//! the MCAP export of a log with both, and the live view of a session.
//!
//! The plate drawn is the world of the configuration recorded in the log's header (for a real
//! cell, describe its plate in `[simulation.world]`). docs/viewing.md says what each panel
//! shows.

use crate::config::{Config, SimulationConfig};
use crate::error::{Context, Result};
use reprise_learn::Skill;
use reprise_runtime::export::mcap::{write_mcap_with, McapReport};
use reprise_runtime::log::LogHeader;
use reprise_runtime::viz::{LiveOptions, LiveServer, Plate, VizOptions};
use reprise_sim::WorldConfig;
use std::path::Path;

/// The plate and holes of `world` as the viewer draws them.
pub fn plate(world: &WorldConfig) -> Plate {
    Plate {
        top_centre_m: world.plate.top_centre_m,
        thickness_m: world.plate.thickness_m,
        half_size_m: world.plate.half_size_m,
        hole_centres_m: [0, 1, 2, 3].map(|k| world.hole_centre_m(k)),
        hole_radius_m: world.plate.hole_radius_m,
        hole_depth_m: world.plate.hole_depth_m,
        peg_radius_m: world.peg.radius_m,
    }
}

/// Viewer options for a log with `header`: its master→slave map, the plate of the
/// `[simulation.world]` its configuration records (the simulator's defaults when it records
/// none), and `skill` when given.
pub fn options_for_log(header: &LogHeader, skill: Option<&Skill>) -> Result<VizOptions> {
    let mut o = VizOptions::for_header(header)?;
    let world = match header.config.get("simulation") {
        Some(sim) => serde_json::from_value::<SimulationConfig>(sim.clone())
            .context("the log's config.simulation")?
            .world()?,
        None => WorldConfig::default(),
    };
    o.plate = Some(plate(&world));
    o.skill = skill.cloned();
    Ok(o)
}

/// Viewer options for a session of `cfg`.
pub fn options_for_config(cfg: &Config, skill: Option<&Skill>) -> Result<VizOptions> {
    let mut h = LogHeader::new(
        reprise_hal::DeviceInfo::phantom_omni("master", "config"),
        reprise_hal::DeviceInfo::phantom_premium_15a("slave", "config"),
        cfg.control_loop.rate_hz,
        "config",
    );
    h.config = serde_json::to_value(cfg)?;
    options_for_log(&h, skill)
}

/// Export the log at `log` to MCAP at `out` (created; an existing file is replaced), with the
/// plate of its configuration and `skill`'s phase and predicted path.
pub fn export_mcap(log: &Path, out: &Path, skill: Option<&Skill>) -> Result<McapReport> {
    let r = std::io::BufReader::new(
        std::fs::File::open(log).with_context(|| format!("cannot open {}", log.display()))?,
    );
    let w = std::io::BufWriter::new(
        std::fs::File::create(out).with_context(|| format!("cannot create {}", out.display()))?,
    );
    let report = write_mcap_with(r, w, |h| {
        options_for_log(h, skill).map_err(|e| {
            reprise_runtime::export::ExportError::Encode(format!("viewer options: {e}"))
        })
    })
    .with_context(|| format!("cannot export {}", log.display()))?;
    Ok(report)
}

/// Start the live view of sessions of `cfg` (devices described as the configuration's), to be
/// attached with [`crate::session::Session::set_live`].
pub fn start_live(cfg: &Config, opts: &LiveOptions) -> Result<LiveServer> {
    let viz = options_for_config(cfg, None)?;
    let mut h = LogHeader::new(
        reprise_hal::DeviceInfo::phantom_omni("master", "config"),
        reprise_hal::DeviceInfo::phantom_premium_15a("slave", "config"),
        cfg.control_loop.rate_hz,
        "live",
    );
    h.software = format!("reprise {}", env!("CARGO_PKG_VERSION"));
    if matches!(cfg.master, crate::DeviceConfig::Sim(_)) {
        h.aux_names = crate::session::AUX_NAMES.map(String::from);
    }
    let (server, _) = LiveServer::start(&h, viz, opts).context("cannot start the live view")?;
    Ok(server)
}
