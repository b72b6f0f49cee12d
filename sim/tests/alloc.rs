//! Steady-state `read` and `command` of the simulated devices, operator included, do not allocate.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    Device, ImpedanceCommand, Master, MasterCommand, MasterToSlave, Slave, SlaveCommand, Vec3,
    VirtualTime,
};
use reprise_sim::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only the test's own thread counts (the test harness allocates in its threads).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    COUNTING.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::Relaxed);
    tick(5000);
    let after = ALLOCS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after - before, 0);
}
