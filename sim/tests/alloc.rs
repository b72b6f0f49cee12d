//! Steady-state `read` and `command` of the simulated devices, operator included, do not allocate.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    Device, ImpedanceCommand, Master, MasterCommand, MasterToSlave, Slave, SlaveCommand, Vec3,
    VirtualTime,
};
use reprise_sim::*;
use reprise_test_support::{allocations, arm, disarm, CountingAlloc};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn steady_state_reads_and_commands_do_not_allocate() {
    let vt = VirtualTime::new();
    let world = WorldConfig::default();
    let mut slave = SimSlave::new(SimSlaveConfig::default(), world, vt.shared()).unwrap();
    let script = vec![Action::Take(TakeSpec::default())];
    let op = SimOperator::new(OperatorConfig::default(), world, slave.view(), script, 9);
    let mut master = SimMaster::new(SimMasterConfig::default(), vt.shared())
        .unwrap()
        .with_driver(Box::new(op));
    master.start().unwrap();
    slave.start().unwrap();
    let map = MasterToSlave::default();
    let mut tick = |n: usize| {
        for _ in 0..n {
            vt.advance_by(1_000_000);
            let m = master.read().unwrap();
            let _ = slave.read().unwrap();
            let cmd = ImpedanceCommand::hold(
                map.map_position(&m.position_m),
                Vec3::repeat(800.0),
                Vec3::repeat(8.0),
            );
            slave.command(&SlaveCommand::Impedance(cmd)).unwrap();
            master.command(&MasterCommand::zero()).unwrap();
        }
    };
    tick(100);
    let before = allocations();
    arm();
    tick(5000);
    disarm();
    let after = allocations();
    assert_eq!(after - before, 0);
}
