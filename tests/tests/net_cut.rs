//! A cut in the network, end to end: the operator teleoperates the simulated slave through the
//! network backend on loopback (lockstep with the virtual clock); both directions are cut for
//! 300 ms. The supervisor's watchdog trips to Hold (cause: the watchdog), the device server
//! holds the slave on its own watchdog, the link comes back — and the supervisor stays in Hold
//! until an engage, after which teleoperation aligns and engages again and commands reach the
//! slave once more. (The two halves are also tested alone: `hal/tests/net_watchdog.rs` and
//! `crates/runtime/tests/supervisor_transitions.rs`.)
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_cell::devices::{self, Devices, NetMode};
use reprise_hal::net::Impairment;
use reprise_hal::{Device, SlaveCommand};
use reprise_runtime::log::{read_log, LogHeader};
use reprise_runtime::supervisor::{Command, Supervisor};
use reprise_runtime::{
    Cause, Clock, Config, ControlLoop, Event, Mode, Recorder, RecorderConfig, RunLimit, TickInput,
    TickOutput, TripReason, VirtualClock,
};
use reprise_sim::{Action, OperatorConfig, WorldConfig};

const CUT_START_S: f64 = 3.0;
const CUT_S: f64 = 0.3;
const ENGAGE_AT_S: f64 = 5.0;
const RUN_S: f64 = 7.0;

#[test]
fn a_network_cut_holds_the_slave_until_the_operator_engages_again() {
    let dir = tempfile::tempdir().unwrap();
    let log_path = dir.path().join("cut.rlog");
    let cfg = Config::default();
    let clock = VirtualClock::new();
    let cut: Impairment = format!("cut={}ms@{}s,seed=5", CUT_S * 1e3, CUT_START_S)
        .parse()
        .unwrap();
    let devs: Devices = devices::sim_cell(
        WorldConfig::default(),
        OperatorConfig::default(),
        vec![Action::Idle(RUN_S + 5.0)],
        5,
        clock.time_source(),
        NetMode::Loopback {
            lockstep: true,
            impairment: Some(cut),
        },
    )
    .unwrap();
    let Devices {
        master,
        slave,
        links,
        lockstep,
        ..
    } = devs;
    let server = lockstep.expect("a lockstep loopback server");
    let supervisor = Supervisor::new(cfg.sections(), master.info(), slave.info()).unwrap();
    let sender = supervisor.command_sender();
    let hdr = LogHeader::new(
        master.info().clone(),
        slave.info().clone(),
        cfg.control_loop.rate_hz,
        clock.name(),
    );
    let (recorder, sink) =
        Recorder::create(&log_path, &hdr, &RecorderConfig::from(&cfg.recording)).unwrap();
    let engage_tick = (ENGAGE_AT_S * cfg.control_loop.rate_hz).round() as u64;
    let mut engaged_sent = false;
    let lp = ControlLoop::new(
        master,
        slave,
        supervisor,
        Box::new(clock),
        cfg.control_loop.clone(),
    )
    .with_recorder(sink)
    .with_probe(move |inp: &TickInput, _: &TickOutput| {
        if inp.tick >= engage_tick && !engaged_sent {
            engaged_sent = sender.send(Command::Engage).is_ok();
        }
        [0.0; 4]
    });
    let (lp, stats) = lp
        .spawn(RunLimit::duration_s(RUN_S))
        .unwrap()
        .join()
        .unwrap();
    let (mut master, mut slave, _, _) = lp.into_parts();
    let _ = slave.disable();
    let _ = master.disable();
    recorder.finish(Some(stats.summary())).unwrap();
    let log = read_log(&log_path).unwrap();
    let t = |f: &reprise_runtime::log::Frame| f.time_ns as f64 * 1e-9;

    // Every mode change, with its cause.
    let changes: Vec<(f64, Mode, Mode, Cause)> = log
        .frames
        .iter()
        .flat_map(|f| {
            f.events.iter().filter_map(move |e| match *e {
                Event::ModeChanged { from, to, cause } => Some((t(f), from, to, cause)),
                _ => None,
            })
        })
        .collect();
    println!("{changes:#?}");
    let mode_at = |s: f64| {
        log.frames
            .iter()
            .take_while(|f| t(f) <= s)
            .last()
            .map(|f| f.mode)
            .unwrap()
    };
    // Teleoperating before the cut.
    assert_eq!(mode_at(CUT_START_S - 0.1), Mode::TeleopEngaged);
    // The cut trips the supervisor's watchdog within a few ticks of its start.
    let trip = changes
        .iter()
        .find(|c| c.2 == Mode::Hold)
        .expect("the cut put the supervisor in Hold");
    // The client repeats the last State: stale after `safety.stale_ticks`, silent after the watchdog.
    assert!(
        matches!(
            trip.3,
            Cause::Trip(TripReason::Stale | TripReason::Watchdog)
        ),
        "{trip:?}"
    );
    assert!(
        trip.0 > CUT_START_S && trip.0 < CUT_START_S + 0.1,
        "tripped at {} s",
        trip.0
    );
    // The link is back at CUT_START_S + CUT_S, but Hold is left only by the engage.
    for s in [CUT_START_S + CUT_S + 0.1, ENGAGE_AT_S - 0.05] {
        assert_eq!(mode_at(s), Mode::Hold, "at {s} s");
    }
    assert!(
        !changes
            .iter()
            .any(|c| c.1 == Mode::Hold && c.0 < ENGAGE_AT_S),
        "{changes:#?}"
    );
    let leave = changes
        .iter()
        .find(|c| c.1 == Mode::Hold)
        .expect("the engage left Hold");
    assert_eq!(leave.3, Cause::Command, "{leave:?}");
    assert!(leave.0 >= ENGAGE_AT_S && leave.0 < ENGAGE_AT_S + 0.01);
    // Teleoperation aligned and engaged again, and its commands reach the slave.
    assert_eq!(mode_at(RUN_S - 0.01), Mode::TeleopEngaged, "{changes:#?}");
    let last = log.frames.last().unwrap();
    assert!(matches!(last.slave_cmd, SlaveCommand::Impedance(_)));

    // The server held the slave on its own watchdog during the cut, and the engage released it.
    let srv = server.lock().unwrap();
    let st = srv.stats();
    println!("server: {st:?}");
    assert!(st.watchdog_trips >= 1, "{st:?}");
    assert!(!srv.is_held(reprise_hal::net::Target::Slave));
    assert!(st.impair.dropped_cut > 0);
    // The client declared the link lost once, and it recovered.
    let lost: u64 = links.iter().map(|l| l.stats().links_lost).sum();
    assert!(lost >= 1);
    assert!(links.iter().all(|l| !l.is_lost()));
}
