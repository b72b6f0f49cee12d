//! The HAL conformance suite passes over the network backend: a fake master and a fake slave
//! (which pass the suite themselves) served by a `DeviceServer` thread on loopback, driven
//! through `NetMaster` / `NetSlave`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod net_support;

use net_support::{test_key, FakeMaster, FakeSlave};
use reprise_hal::conformance::{master_suite, slave_suite, SuiteConfig};
use reprise_hal::net::{ClientConfig, NetLink, NoDevice, Roles, ServerConfig, ServerHandle};
use reprise_hal::MonotonicTime;
use std::time::Duration;

/// Wall clock here: generous watchdogs so a stall of a loaded machine does not trip them.
fn server_config() -> ServerConfig {
    let mut c = ServerConfig::new(test_key());
    c.watchdog_ns = 1_000_000_000;
    c
}

fn client_config(server: &std::net::SocketAddr, roles: Roles) -> ClientConfig {
    let mut c = ClientConfig::new(*server, test_key(), roles);
    c.watchdog_ns = 1_000_000_000;
    c
}

fn sleep(ns: u64) {
    std::thread::sleep(Duration::from_nanos(ns));
}

#[test]
fn fake_devices_pass_the_suite_directly() {
    let time = MonotonicTime::new();
    master_suite(
        &mut || FakeMaster::new(time.shared()),
        &mut sleep,
        &SuiteConfig::default(),
    )
    .unwrap();
    slave_suite(
        &mut || FakeSlave::new(time.shared()),
        &mut sleep,
        &SuiteConfig::default(),
    )
    .unwrap();
}

#[test]
fn network_master_passes_the_conformance_suite() {
    let time = MonotonicTime::new();
    let mut servers: Vec<ServerHandle<FakeMaster, NoDevice>> = Vec::new();
    let report = master_suite(
        &mut || {
            let h =
                DeviceServerMaster::master_only(server_config(), FakeMaster::new(time.shared()))
                    .unwrap()
                    .spawn()
                    .unwrap();
            let link = NetLink::connect(client_config(&h.local_addr(), Roles::Master)).unwrap();
            servers.push(h);
            link.master().unwrap()
        },
        &mut sleep,
        &SuiteConfig::default(),
    )
    .unwrap();
    println!("master over the network: {report:?}");
}

type DeviceServerMaster = reprise_hal::net::DeviceServer<FakeMaster, NoDevice>;
type DeviceServerSlave = reprise_hal::net::DeviceServer<NoDevice, FakeSlave>;

#[test]
fn network_slave_passes_the_conformance_suite() {
    let time = MonotonicTime::new();
    let mut servers: Vec<ServerHandle<NoDevice, FakeSlave>> = Vec::new();
    let report = slave_suite(
        &mut || {
            let h = DeviceServerSlave::slave_only(server_config(), FakeSlave::new(time.shared()))
                .unwrap()
                .spawn()
                .unwrap();
            let link = NetLink::connect(client_config(&h.local_addr(), Roles::Slave)).unwrap();
            servers.push(h);
            link.slave().unwrap()
        },
        &mut sleep,
        &SuiteConfig::default(),
    )
    .unwrap();
    println!("slave over the network: {report:?}");
}
