//! One loop tick's compute with simulated devices (reprise-sim's Omni driven by the simulated
//! operator and Premium 1.5A, the supervisor in teleoperation, recording on), on a virtual clock:
//! the figure is the wall-clock cost of a tick, what the loop must fit in its 1 ms period.
//! Also the bare loop overhead with the fake devices and an idle handler, without recording.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use reprise_hal::{Device, VirtualTime};
use reprise_runtime::clock::VirtualClock;
use reprise_runtime::config::LoopConfig;
use reprise_runtime::fake::fake_pair_on;
use reprise_runtime::log::LogHeader;
use reprise_runtime::supervisor::Supervisor;
use reprise_runtime::{
    Config, ControlLoop, Events, Mode, Recorder, RecorderConfig, RunLimit, TickHandler, TickInput,
    TickOutput,
};
use reprise_sim::{
    Action, OperatorConfig, SimMaster, SimMasterConfig, SimOperator, SimSlave, SimSlaveConfig,
    TakeSpec, WorldConfig,
};

struct Idle;
impl TickHandler for Idle {
    fn tick(&mut self, _: &TickInput, _: &mut Events) -> TickOutput {
        TickOutput::idle(Mode::Disabled)
    }
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    // Simulated cell, supervisor, recording.
    let time = VirtualTime::new();
    let world = WorldConfig::default();
    let mut slave = SimSlave::new(SimSlaveConfig::default(), world, time.shared()).unwrap();
    let script = vec![Action::Take(TakeSpec {
        start_hole: 0,
        cycles: 1000,
        ..TakeSpec::default()
    })];
    let op = SimOperator::new(OperatorConfig::default(), world, slave.view(), script, 7);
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
    let (rec, sink) = Recorder::create(
        &dir.path().join("bench.rlog"),
        &header,
        &RecorderConfig::default(),
    )
    .unwrap();
    let mut lp = ControlLoop::new(
        master,
        slave,
        sup,
        Box::new(VirtualClock::with_time(time)),
        LoopConfig::default(),
    )
    .with_recorder(sink);
    lp.run(RunLimit::ticks(2_000)); // past start-up and alignment
    c.bench_function(
        "tick: sim devices + operator + supervisor + recording",
        |b| {
            b.iter_custom(|iters| {
                let t = std::time::Instant::now();
                lp.run(RunLimit::ticks(iters));
                t.elapsed()
            })
        },
    );
    drop(lp);
    let _ = rec.finish(None);

    let time = VirtualTime::new();
    let (m, s) = fake_pair_on(&time);
    let mut lp = ControlLoop::new(
        m,
        s,
        Idle,
        Box::new(VirtualClock::with_time(time)),
        LoopConfig::default(),
    );
    c.bench_function(
        "tick: loop overhead (fake devices, idle handler, no recording)",
        |b| {
            b.iter_custom(|iters| {
                let t = std::time::Instant::now();
                lp.run(RunLimit::ticks(iters));
                t.elapsed()
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
