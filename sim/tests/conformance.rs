//! Both simulated devices pass the HAL's shared conformance suite.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::conformance::{master_suite, slave_suite, SuiteConfig};
use reprise_hal::VirtualTime;
use reprise_sim::{SimMaster, SimMasterConfig, SimSlave, SimSlaveConfig, WorldConfig};

#[test]
fn sim_master_passes_the_conformance_suite() {
    let vt = VirtualTime::new();
    let r = master_suite(
        &mut || SimMaster::new(SimMasterConfig::default(), vt.shared()).unwrap(),
        &mut |ns| vt.advance_by(ns),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}

#[test]
fn sim_slave_passes_the_conformance_suite() {
    let vt = VirtualTime::new();
    let r = slave_suite(
        &mut || {
            SimSlave::new(
                SimSlaveConfig::default(),
                WorldConfig::default(),
                vt.shared(),
            )
            .unwrap()
        },
        &mut |ns| vt.advance_by(ns),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}

#[test]
fn sim_master_driven_by_an_operator_passes_the_conformance_suite() {
    let vt = VirtualTime::new();
    let world = WorldConfig::default();
    let slave = SimSlave::new(SimSlaveConfig::default(), world, vt.shared()).unwrap();
    let view = slave.view();
    let r = master_suite(
        &mut || {
            let op =
                reprise_sim::SimOperator::new(Default::default(), world, view.clone(), vec![], 1);
            SimMaster::new(SimMasterConfig::default(), vt.shared())
                .unwrap()
                .with_driver(Box::new(op))
        },
        &mut |ns| vt.advance_by(ns),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}
