//! The steady-state path does not allocate: client `read`/`command` and server `poll_once`,
//! counted with a counting global allocator.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{track, Rig};
use reprise_hal::{Master, MasterCommand, Slave, Vec3};
use reprise_test_support::{allocations, arm, disarm, CountingAlloc};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn steady_state_read_command_and_poll_do_not_allocate() {
    // Impaired both ways, so the delay queue is exercised too.
    let imp = "loss=0.02,delay=1ms,jitter=500us,duplicate=0.01,corrupt=0.01,seed=3"
        .parse()
        .unwrap();
    let mut rig = Rig::new(|s| s.impairment = imp, |c| c.impairment = imp);
    for _ in 0..50 {
        rig.tick(Some(track(Vec3::zeros()))).unwrap();
    }
    let before = allocations();
    arm();
    for i in 0..2000 {
        let p = Vec3::new(0.01 * (i as f64 * 0.01).sin(), 0.0, 0.0);
        rig.tick(Some(track(p))).unwrap();
        let _ = rig.master.read().unwrap();
        rig.master
            .command(&MasterCommand {
                force_n: Vec3::new(0.1, 0.0, 0.0),
            })
            .unwrap();
    }
    disarm();
    let after = allocations();
    assert_eq!(after - before, 0, "allocations in 2000 steady-state ticks");
    let _ = rig.slave.read();
}
