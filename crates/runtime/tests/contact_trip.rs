//! The push trip on what the slave really reports. The simulated Premium reports the contact
//! estimate the hardware makes (`−F_applied`, no force sensor), which never exceeds the motors'
//! own (ramping) limit, so no threshold on the estimate above that limit can fire. Driven into
//! the plate, the slave stops while the command keeps asking for more than the motors give:
//! the safety layer trips `Force` on the force the command asks for at the measured state,
//! before its force limit, once that has stayed above `trip_push_force_n` with the slave
//! standing still for `trip_push_time_ms`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    Device, DeviceInfo, ImpedanceCommand, MasterCommand, MasterState, Slave, SlaveCommand, Vec3,
    VirtualTime,
};
use reprise_runtime::safety::{Safety, SafetyConfig};
use reprise_runtime::{Events, TickInput, TripReason};
use reprise_sim::{SimSlave, SimSlaveConfig, WorldConfig};

/// The slave 2 mm above the plate top, commanded (through the safety layer, at 1 kHz) towards
/// `depth_m` below the top with stiffness `k`. Returns the tick of the first `Force` trip and
/// the largest contact estimate seen, N.
fn press(k: f64, depth_m: f64, ticks: u64) -> (Option<u64>, f64) {
    let vt = VirtualTime::new();
    let cfg = SimSlaveConfig::default();
    let mut s = SimSlave::new(cfg, WorldConfig::default(), vt.shared()).unwrap();
    s.start().unwrap();
    let top = s.world().plate_top_y_m();
    s.teleport(&Vec3::new(0.01, top + 0.002, 0.01)).unwrap();
    let master = DeviceInfo::phantom_omni("m", "test");
    let mut safety = Safety::new(&SafetyConfig::default(), s.info(), &master).unwrap();
    let target = Vec3::new(0.01, top - depth_m, 0.01);
    let mut ev = Events::default();
    let mut st = s.read().unwrap();
    let mut est_max: f64 = 0.0;
    for tick in 1..=ticks {
        let inp = TickInput {
            tick,
            t_s: tick as f64 * 1e-3,
            dt_s: 1e-3,
            master: MasterState {
                stamp: st.stamp,
                ..MasterState::default()
            },
            slave: st,
            master_fresh: true,
            slave_fresh: true,
        };
        if let Some(r) = safety.check_input(&inp, false, &mut ev) {
            panic!("input trip {r:?} at tick {tick}");
        }
        let cmd = SlaveCommand::Impedance(ImpedanceCommand::hold(
            target,
            Vec3::repeat(k),
            Vec3::repeat(16.0),
        ));
        let out = safety.filter(cmd, MasterCommand::zero(), &inp, &mut ev);
        ev.clear();
        if out.trip == Some(TripReason::Force) {
            return (Some(tick), est_max);
        }
        assert_eq!(out.trip, None, "tick {tick}");
        s.command(&out.slave).unwrap();
        vt.advance_by(1_000_000);
        st = s.read().unwrap();
        est_max = est_max.max(st.contact_force_n.norm());
    }
    (None, est_max)
}

#[test]
fn a_slave_pushed_into_the_plate_trips_on_the_force_its_command_asks_for() {
    let peak = DeviceInfo::phantom_premium_15a("s", "t").peak_force_n;
    // 3500 N/m towards 20 mm below the top (70 N asked) and the executor's 1200 N/m towards
    // 20 mm (24 N): the slave touches the plate within 10 ms, bounces and settles below 1 cm/s
    // (measured: trips at ticks 236 and 214), then 100 ms of push trip it.
    for k in [3500.0, 1200.0] {
        let (at, est) = press(k, 0.02, 1000);
        let at = at.unwrap_or_else(|| panic!("K = {k}: no trip in 1 s"));
        println!("K = {k} N/m: tripped at tick {at}, estimate at most {est:.2} N");
        assert!((100..=300).contains(&at), "K = {k}: tripped at tick {at}");
        // The estimate itself never exceeded the peak: no trip on it could have fired.
        assert!(est <= peak + 1e-9, "{est}");
    }
}

#[test]
fn a_press_the_threshold_allows_goes_on_without_a_trip() {
    // 1200 N/m towards 10 mm below the top: 12 N asked, about what a learned dip overshooting
    // the hole bottom by 10 mm asks for. Below the 20 N threshold: no trip in 2 s.
    let (at, _) = press(1200.0, 0.01, 2000);
    assert_eq!(at, None);
}
