//! `reprise serve`: the device server — serves a master, a slave or both over the authenticated
//! UDP protocol of `docs/protocol.md`, so a `net` device elsewhere drives them.

use anyhow::{bail, Context};
use reprise_hal::net::{DeviceServer, Impairment, Key, NoDevice, Roles, ServerConfig, ServerStats};
use reprise_hal::{Master, MonotonicTime, Slave};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Which devices to serve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulated PHANToM Omni and Premium 1.5A of `reprise-sim`, on the monotonic clock.
    Sim,
    /// Real devices through OpenHaptics.
    Openhaptics,
}

/// Serve devices over the network: `reprise serve --backend sim --listen 127.0.0.1:7878
/// --key-file reprise.key --role slave`. The device loop runs at 1 kHz on its own thread; one
/// client session at a time; a client silent for the watchdog time puts the slave in hold.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Device backend.
    #[arg(long, value_enum, default_value_t = Backend::Sim)]
    pub backend: Backend,
    /// Address to listen on (loopback unless told otherwise).
    #[arg(long, default_value = "127.0.0.1:7878")]
    pub listen: SocketAddr,
    /// Pre-shared key file (from `reprise keygen`; must be mode 0600).
    #[arg(long)]
    pub key_file: PathBuf,
    /// Devices to serve: master, slave or both.
    #[arg(long, default_value = "slave")]
    pub role: Roles,
    /// Fault injection on what the server sends, e.g. "loss=0.05,delay=2ms,jitter=1ms"
    /// (keys: loss, delay, jitter, dist, reorder, reorder-gap, duplicate, corrupt, cut, seed;
    /// see docs/protocol.md).
    #[arg(long)]
    pub impair: Option<Impairment>,
    /// Command watchdog, ms.
    #[arg(long, default_value_t = 20.0)]
    pub watchdog_ms: f64,
    /// Cell configuration: with `--backend openhaptics`, the names and `[master.hd]` /
    /// `[slave.hd]` settings of its `backend = "openhaptics"` devices (the same file `record` and
    /// `run` read on a one-PC set-up).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// OpenHaptics device name of the master (overrides the configuration's; empty: the
    /// configuration's, else the default device).
    #[arg(long, default_value = "")]
    pub master_name: String,
    /// OpenHaptics device name of the slave (as --master-name).
    #[arg(long, default_value = "")]
    pub slave_name: String,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Seconds between status lines on stderr (0: none).
    #[arg(long, default_value_t = 5.0)]
    pub status_every_s: f64,
    /// Print the final statistics as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Build the devices and serve them until SIGINT (Ctrl-C), SIGTERM or `--duration-s`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let key = Key::from_file(&args.key_file).context("loading the key file")?;
    if !(args.watchdog_ms.is_finite() && args.watchdog_ms > 0.0) {
        bail!(
            "--watchdog-ms must be a positive number of milliseconds, not {}",
            args.watchdog_ms
        );
    }
    let mut cfg = ServerConfig::new(key);
    cfg.listen = args.listen;
    cfg.watchdog_ns = (args.watchdog_ms * 1e6).round() as u64;
    cfg.impairment = args.impair.unwrap_or_default();
    match args.backend {
        Backend::Openhaptics => serve_openhaptics(cfg, &args),
        Backend::Sim => serve_sim(cfg, &args),
    }
}

/// Serve real devices through the OpenHaptics HD library (loaded at run time; set
/// `REPRISE_HD_LIBRARY` to its path if it is not on the library path). See docs/openhaptics.md.
fn serve_openhaptics(cfg: ServerConfig, args: &Args) -> anyhow::Result<()> {
    use reprise_cell::bringup::openhaptics_devices;
    use reprise_hal::openhaptics::{OhConfig, OpenHapticsMaster, OpenHapticsSlave};
    let cell = super::load_config(args.config.as_deref())?;
    let configured = openhaptics_devices(&cell);
    // Each role: the configuration's device of that role, the flag's name over its name.
    let settings = |role: &str, flag: &str| {
        let own = configured.iter().find(|(r, _)| *r == role).map(|(_, o)| *o);
        let name = if flag.is_empty() {
            own.map_or_else(String::new, |o| o.name.clone())
        } else {
            flag.to_owned()
        };
        (name, own.map_or_else(OhConfig::default, |o| o.hd.clone()))
    };
    let (master_name, master_hd) = settings("master", &args.master_name);
    let (slave_name, slave_hd) = settings("slave", &args.slave_name);
    if args.role == Roles::Both
        && master_name == slave_name
        && master_hd.library_path == slave_hd.library_path
    {
        bail!(
            "--role both opens two devices, and both are named {:?}{}: two devices need two names \
             (--master-name and --slave-name, or `name` in [master] and [slave] of --config), each the \
             device's name in Touch Setup / PHANToM Configuration",
            master_name,
            if master_name.is_empty() { " (the default device)" } else { "" }
        );
    }
    let prompts: Vec<String> = reprise_cell::bringup::encoder_reset_prompts(&cell)
        .into_iter()
        .filter(|p| match args.role {
            Roles::Master => p.starts_with("[master]"),
            Roles::Slave => p.starts_with("[slave]"),
            Roles::Both => true,
        })
        .collect();
    super::confirm_encoder_reset(&prompts)?;
    let master = || {
        OpenHapticsMaster::open_named(&master_name, &master_hd)
            .with_context(|| format!("opening the OpenHaptics master {master_name:?}"))
    };
    let slave = || {
        OpenHapticsSlave::open_named(&slave_name, &slave_hd)
            .with_context(|| format!("opening the OpenHaptics slave {slave_name:?}"))
    };
    match args.role {
        Roles::Master => serve(
            DeviceServer::<_, NoDevice>::master_only(cfg, master()?)?,
            args,
        ),
        Roles::Slave => serve(
            DeviceServer::<NoDevice, _>::slave_only(cfg, slave()?)?,
            args,
        ),
        Roles::Both => serve(
            DeviceServer::bind(cfg, Some(master()?), Some(slave()?))?,
            args,
        ),
    }
}

fn serve_sim(cfg: ServerConfig, args: &Args) -> anyhow::Result<()> {
    use reprise_sim::{SimMaster, SimMasterConfig, SimSlave, SimSlaveConfig, WorldConfig};
    let time = MonotonicTime::new().shared();
    let master = || {
        SimMaster::new(SimMasterConfig::default(), time.clone())
            .context("building the simulated master")
    };
    let slave = || {
        SimSlave::new(
            SimSlaveConfig::default(),
            WorldConfig::default(),
            time.clone(),
        )
        .context("building the simulated slave")
    };
    match args.role {
        Roles::Master => serve(
            DeviceServer::<_, NoDevice>::master_only(cfg, master()?)?,
            args,
        ),
        Roles::Slave => serve(
            DeviceServer::<NoDevice, _>::slave_only(cfg, slave()?)?,
            args,
        ),
        Roles::Both => serve(
            DeviceServer::bind(cfg, Some(master()?), Some(slave()?))?,
            args,
        ),
    }
}

fn serve<M, S>(server: DeviceServer<M, S>, args: &Args) -> anyhow::Result<()>
where
    M: Master + Send + 'static,
    S: Slave + Send + 'static,
{
    let addr = server.local_addr();
    let impair = server.config().impairment;
    let handle = server.spawn()?;
    eprintln!(
        "serving {:?} ({:?} backend) on {addr}, watchdog {} ms, impairment {impair}; Ctrl-C to stop",
        args.role, args.backend, args.watchdog_ms
    );
    // tokio carries the control plane of the command line: waiting for Ctrl-C or the duration,
    // and the periodic status. The device loop and the protocol run on the server's own thread.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    let why = rt.block_on(async {
        // SIGINT and SIGTERM (Windows: Ctrl-C, Ctrl-Break, closing the console) stop the
        // server the same way as the end of `--duration-s`, in every mode: Bye to the client,
        // commanded devices held, final statistics printed.
        let stop = crate::stop_signal::requested();
        tokio::pin!(stop);
        let duration = async {
            match args.duration_s {
                Some(s) => tokio::time::sleep(Duration::from_secs_f64(s.max(0.0))).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::pin!(duration);
        let every = Duration::from_secs_f64(if args.status_every_s > 0.0 { args.status_every_s } else { 3600.0 });
        let mut ticker = tokio::time::interval(every);
        ticker.tick().await;
        let why = loop {
            tokio::select! {
                _ = &mut duration => break "duration",
                r = &mut stop => break r.context("installing the stop-signal handlers")?,
                _ = ticker.tick() => if args.status_every_s > 0.0 { eprintln!("{}", status_line(&handle.stats())) },
            }
        };
        anyhow::Ok(why)
    })?;
    let server = handle.stop()?;
    let st = server.stats();
    eprintln!(
        "stopped ({why}; session ended with Bye, commanded devices held): {}",
        status_line(&st)
    );
    if args.json {
        println!("{}", stats_json(&st));
    }
    Ok(())
}

fn status_line(s: &ServerStats) -> String {
    format!(
        "ticks {} overruns {} sessions {} hellos refused {} (role {}) challenges {} trips {} applied {} refused {} limited {} | {}",
        s.ticks,
        s.overruns,
        s.sessions_opened,
        s.hellos_refused,
        s.hellos_refused_role,
        s.challenges_sent,
        s.watchdog_trips,
        s.commands_applied,
        s.commands_refused,
        s.commands_limited,
        s.link
    )
}

fn stats_json(s: &ServerStats) -> serde_json::Value {
    let rejected: serde_json::Map<String, serde_json::Value> = s
        .link
        .rejected
        .nonzero()
        .map(|(r, n)| (r.as_str().to_owned(), n.into()))
        .collect();
    serde_json::json!({
        "ticks": s.ticks,
        "overruns": s.overruns,
        "sessions_opened": s.sessions_opened,
        "sessions_ended": s.sessions_ended,
        "hellos_refused": s.hellos_refused,
        "hellos_refused_role": s.hellos_refused_role,
        "challenges_sent": s.challenges_sent,
        "bad_cookies": s.bad_cookies,
        "hellos_too_short": s.hellos_too_short,
        "hellos_busy": s.hellos_busy,
        "commands_limited": s.commands_limited,
        "commands_ignored_held": s.commands_ignored_held,
        "lifecycle_requests": s.lifecycle_requests,
        "watchdog_trips": s.watchdog_trips,
        "commands_applied": s.commands_applied,
        "commands_refused": s.commands_refused,
        "received": s.link.received,
        "sent": s.link.sent,
        "lost": s.link.lost,
        "late": s.link.late,
        "duplicate": s.link.duplicate,
        "rejected": rejected,
        "rtt_p50_ns": s.link.rtt.quantile_upper_ns(0.5),
        "rtt_p99_ns": s.link.rtt.quantile_upper_ns(0.99),
        "rtt_max_ns": s.link.rtt.max_ns(),
    })
}
