//! A device that is not enabled while its reads still succeed (a remote slave held by its
//! server after its commands stopped arriving — a one-way network cut) is not fresh: the
//! supervisor's watchdog sends the cell to Hold, and only an engage, which re-enables the devices
//! through the loop, brings teleoperation back.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{Device, DeviceInfo, DeviceStatus, ErrorKind, Vec3, VirtualTime};
use reprise_runtime::fake::fake_pair_on;
use reprise_runtime::supervisor::{Command, Supervisor};
use reprise_runtime::{Cause, Config, ControlLoop, Mode, RunLimit, TripReason, VirtualClock};

#[test]
fn a_faulted_slave_sends_the_cell_to_hold_and_an_engage_re_enables_it() {
    let time = VirtualTime::new();
    let (m, mut s) = fake_pair_on(&time);
    s.set_position(Vec3::new(0.0, -0.03, 0.0));
    let cfg = Config::default();
    let sup = Supervisor::new(
        cfg.sections(),
        &DeviceInfo::phantom_omni("m", "fake"),
        &DeviceInfo::phantom_premium_15a("s", "fake"),
    )
    .unwrap();
    let sender = sup.command_sender();
    let mut lp = ControlLoop::new(
        m,
        s,
        sup,
        Box::new(VirtualClock::with_time(time)),
        cfg.control_loop.clone(),
    );
    lp.run(RunLimit::ticks(500));
    let engaged = lp.handler().mode();
    assert!(
        matches!(engaged, Mode::TeleopEngaged | Mode::TeleopAligning),
        "{engaged:?}"
    );
    // The slave faults; its reads go on succeeding.
    lp.slave_mut()
        .set_status(DeviceStatus::Fault(ErrorKind::CommunicationLost));
    lp.run(RunLimit::ticks(30));
    assert_eq!(lp.handler().mode(), Mode::Hold);
    assert_eq!(
        lp.handler().status().hold_cause,
        Some(Cause::Trip(TripReason::Watchdog))
    );
    // The fault clears on the device's side but the device is not enabled (the fake's `enable`
    // refuses from Fault; a remote device's server clears its hold only on an enable): still
    // Hold, until an engage, which waits for the loop to enable the slave.
    lp.slave_mut().set_status(DeviceStatus::Calibrated);
    lp.run(RunLimit::ticks(100));
    assert_eq!(lp.handler().mode(), Mode::Hold);
    sender.send(Command::Engage).unwrap();
    lp.run(RunLimit::ticks(5));
    // The loop enabled the slave again and teleoperation is aligning.
    assert_eq!(lp.slave_mut().status(), DeviceStatus::Enabled);
    assert_ne!(lp.handler().mode(), Mode::Hold);
}
