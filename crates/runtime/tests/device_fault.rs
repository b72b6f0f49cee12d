//! A device that is not enabled while its reads still succeed (a remote slave held by its
//! server after its commands stopped arriving — a one-way network cut) is not fresh: the
//! supervisor's watchdog sends the cell to Hold, and only an engage, which re-enables the devices
//! through the loop, brings teleoperation back.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod supervisor_common;

use reprise_hal::{Device, DeviceStatus, ErrorKind};
use reprise_runtime::supervisor::Command;
use reprise_runtime::{Cause, Mode, RunLimit, TripReason};
use supervisor_common::fake_cell_in_teleop;

#[test]
fn a_faulted_slave_sends_the_cell_to_hold_and_an_engage_re_enables_it() {
    let (mut lp, sender) = fake_cell_in_teleop();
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
