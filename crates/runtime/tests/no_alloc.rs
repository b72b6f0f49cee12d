//! The loop's steady state does not allocate: a counting global allocator counts allocations made
//! on the loop thread between two ticks, over thousands of ticks with recording, a live view, a
//! probe, device errors and take requests all active.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{ErrorKind, ImpedanceCommand, MasterCommand, SlaveCommand, Vec3, VirtualTime};
use reprise_runtime::clock::VirtualClock;
use reprise_runtime::config::LoopConfig;
use reprise_runtime::fake::{fake_pair_on, FailEvery};
use reprise_runtime::log::read_log;
use reprise_runtime::{
    ControlLoop, Events, Mode, Recorder, RecorderConfig, RunLimit, TickHandler, TickInput,
    TickOutput,
};
use reprise_test_support::{allocations as allocs, arm, disarm, CountingAlloc};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Follows the master with an impedance setpoint; counts allocations from tick `from` on.
struct Follow {
    from: u64,
}

impl TickHandler for Follow {
    fn tick(&mut self, input: &TickInput, events: &mut Events) -> TickOutput {
        if input.tick == self.from {
            arm();
        }
        if input.tick.is_multiple_of(500) {
            events.push(reprise_runtime::Event::Clamped { limit: 1 });
        }
        let cmd = ImpedanceCommand::hold(
            input.master.position_m,
            Vec3::repeat(300.0),
            Vec3::repeat(3.0),
        );
        TickOutput {
            slave: SlaveCommand::Impedance(cmd),
            master: MasterCommand {
                force_n: Vec3::new(0.1, 0.0, 0.0),
            },
            mode: Mode::TeleopEngaged,
        }
    }
}

#[test]
fn recorded_ticks_allocate_nothing_in_steady_state() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no_alloc.rlog");
    let time = VirtualTime::new();
    let (mut master, mut slave) = fake_pair_on(&time);
    master.fail_read = FailEvery::new(97, ErrorKind::CommunicationLost);
    slave.fail_command = FailEvery::new(89, ErrorKind::LimitExceeded);
    let clock = VirtualClock::with_time(time);
    let header = reprise_runtime::log::LogHeader::new(
        reprise_hal::DeviceInfo::phantom_omni("m", "fake"),
        reprise_hal::DeviceInfo::phantom_premium_15a("s", "fake"),
        1000.0,
        "virtual",
    );
    let cfg = RecorderConfig {
        queue_capacity: 256,
        ..RecorderConfig::default()
    };
    let (recorder, sink) = Recorder::create(&path, &header, &cfg).unwrap();
    let live_opts = reprise_runtime::viz::LiveOptions::at("127.0.0.1:0").unwrap();
    let (live, live_sink) = reprise_runtime::viz::LiveServer::start(
        &header,
        reprise_runtime::viz::VizOptions::default(),
        &live_opts,
    )
    .unwrap();
    let ticks = 20_000u64;
    let mut lp = ControlLoop::new(
        master,
        slave,
        Follow { from: 1_000 },
        Box::new(clock),
        LoopConfig::default(),
    )
    .with_recorder(sink)
    .with_live(live_sink)
    .with_probe(|i: &TickInput, o: &TickOutput| {
        [
            i.t_s,
            i.slave.position_m.x,
            f64::from(o.mode == Mode::TeleopEngaged),
            0.0,
        ]
    });
    let control = lp.control();
    control.request_take_start();
    let stats = lp.run(RunLimit::ticks(ticks / 2));
    control.request_take_toggle();
    let stats2 = lp.run(RunLimit::ticks(ticks / 2));
    disarm();
    let allocs = allocs();
    // The first `run`'s return (a clone of the statistics) and the second `run`'s start are
    // inside the window too: they must not allocate either.
    let report = recorder.finish(Some(stats2.summary())).unwrap();
    assert!(live.stop().frames_received > 0, "the live view was fed");
    assert_eq!(stats.ticks, ticks / 2);
    assert_eq!(stats2.ticks, ticks);
    assert!(stats2.master.read_errors > 0 && stats2.slave.write_errors > 0);
    assert_eq!(stats2.frames_dropped, 0);
    assert_eq!(report.frames_written, ticks);
    assert_eq!(
        allocs, 0,
        "{allocs} allocations on the loop thread in steady state"
    );
    let log = read_log(&path).unwrap();
    assert_eq!(log.frames.len() as u64, ticks);
    assert_eq!(log.takes.len(), 1);
    assert!(log.recovery.is_clean());
}

#[test]
fn the_counter_sees_an_allocation_when_there_is_one() {
    arm();
    let before = allocs();
    let v = std::hint::black_box(vec![1u8; 64]);
    drop(v);
    disarm();
    assert!(allocs() >= before + 2);
}
