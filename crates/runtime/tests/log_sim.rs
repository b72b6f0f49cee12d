//! With the simulated cell (reprise-sim devices, simulated operator, the supervisor): a recorded
//! run is reproducible byte for byte, and the operator's button presses delimit takes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{Device, VirtualTime};
use reprise_runtime::clock::VirtualClock;
use reprise_runtime::config::LoopConfig;
use reprise_runtime::log::{read_log, LogHeader};
use reprise_runtime::supervisor::Supervisor;
use reprise_runtime::{
    Config, ControlLoop, Recorder, RecorderConfig, RunLimit, TickInput, TickOutput,
};
use reprise_sim::{
    Action, OperatorConfig, SimMaster, SimMasterConfig, SimOperator, SimSlave, SimSlaveConfig,
    TakeSpec, WorldConfig,
};
use std::path::Path;

fn record(path: &Path, seed: u64) {
    let time = VirtualTime::new();
    let world = WorldConfig::default();
    let mut slave = SimSlave::new(SimSlaveConfig::default(), world, time.shared()).unwrap();
    let script = vec![
        Action::Idle(1.0),
        Action::Take(TakeSpec {
            start_hole: 1,
            cycles: 1,
            speed: None,
            ..TakeSpec::default()
        }),
        Action::Idle(0.5),
    ];
    let op = SimOperator::new(OperatorConfig::default(), world, slave.view(), script, seed);
    let truth = op.truth();
    let mut master = SimMaster::new(SimMasterConfig::default(), time.shared())
        .unwrap()
        .with_driver(Box::new(op));
    master.start().unwrap();
    slave.start().unwrap();
    let cfg = Config::default();
    let sup = Supervisor::new(cfg.sections(), master.info(), slave.info()).unwrap();
    let header = LogHeader::new(
        master.info().clone(),
        slave.info().clone(),
        1000.0,
        "virtual",
    );
    let (rec, sink) = Recorder::create(path, &header, &RecorderConfig::default()).unwrap();
    let lp = ControlLoop::new(
        master,
        slave,
        sup,
        Box::new(VirtualClock::with_time(time)),
        LoopConfig::default(),
    )
    .with_recorder(sink);
    let control = lp.control();
    let mut lp = lp.with_probe(move |_: &TickInput, _: &TickOutput| {
        if truth.finished() {
            control.stop();
        }
        [
            truth.phase_rad(),
            f64::from(u8::from(truth.take_in_progress())),
            0.0,
            0.0,
        ]
    });
    let stats = lp.run(RunLimit::duration_s(30.0));
    rec.finish(Some(stats.summary())).unwrap();
}

#[test]
fn the_same_seed_records_the_same_bytes_and_the_button_delimits_the_take() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.rlog"), dir.path().join("b.rlog"));
    record(&a, 11);
    record(&b, 11);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let log = read_log(&a).unwrap();
    assert_eq!(log.takes.len(), 1, "{:?}", log.takes);
    assert!(log.takes[0].stopped);
    // The operator's own take flag (aux[1]) agrees with the recorded take on every frame but the
    // boundary ticks.
    let disagree = log
        .frames
        .iter()
        .filter(|f| f.in_take != (f.aux[1] > 0.5))
        .count();
    assert!(disagree <= 4, "{disagree} frames disagree");
}
