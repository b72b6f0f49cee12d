//! Physics of the simulated devices checked against first principles.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    Device, ErrorKind, ImpedanceCommand, Master, MasterCommand, Slave, SlaveCommand, SlaveState,
    Vec3, VirtualTime,
};
use reprise_sim::arm::ArmConfig;
use reprise_sim::{
    ContactSensing, SimMaster, SimMasterConfig, SimSlave, SimSlaveConfig, WorldConfig,
};

const MS: u64 = 1_000_000;

fn slave_with(cfg: SimSlaveConfig) -> (VirtualTime, SimSlave) {
    let vt = VirtualTime::new();
    let mut s = SimSlave::new(cfg, WorldConfig::default(), vt.shared()).unwrap();
    s.start().unwrap();
    (vt, s)
}

fn slave() -> (VirtualTime, SimSlave) {
    slave_with(SimSlaveConfig::default())
}

/// Run `ms` servo periods with `cmd`, returning the states read every period.
fn run(vt: &VirtualTime, s: &mut SimSlave, cmd: SlaveCommand, ms: usize) -> Vec<SlaveState> {
    s.command(&cmd).unwrap();
    (0..ms)
        .map(|_| {
            vt.advance_by(MS);
            s.read().unwrap()
        })
        .collect()
}

fn hold(p: Vec3, k: f64, d: f64) -> SlaveCommand {
    SlaveCommand::Impedance(ImpedanceCommand::hold(p, Vec3::repeat(k), Vec3::repeat(d)))
}

#[test]
fn an_unforced_slave_at_rest_stays_at_rest() {
    let (vt, mut s) = slave();
    let p0 = s.true_position_m();
    run(&vt, &mut s, SlaveCommand::Idle, 2000);
    assert_eq!(s.true_position_m(), p0);
    // Holding its own measured position: the residual quantisation force is below the friction.
    let here = s.read().unwrap().position_m;
    run(&vt, &mut s, hold(here, 1000.0, 5.0), 2000);
    assert!((s.true_position_m() - p0).norm() < 0.03e-3);
}

#[test]
fn an_unforced_master_at_rest_stays_at_rest() {
    let vt = VirtualTime::new();
    let mut m = SimMaster::new(SimMasterConfig::default(), vt.shared()).unwrap();
    m.start().unwrap();
    let p0 = m.true_position_m();
    for _ in 0..2000 {
        vt.advance_by(MS);
        let st = m.read().unwrap();
        assert!(st.in_inkwell);
    }
    assert_eq!(m.true_position_m(), p0);
}

/// Step response at the home configuration (`q = 0`), where `J` and `M` are diagonal, so each axis
/// is a mass–spring–damper of the apparent mass `m = I₃/l₂² + m_tip` along z.
#[test]
fn impedance_step_response_matches_the_stiffness_and_damping() {
    let arm = ArmConfig::default().frictionless();
    let home = arm.kinematics.forward(&[0.0; 3]);
    let cfg = SimSlaveConfig {
        arm,
        initial_position_m: home,
        ..SimSlaveConfig::default()
    };
    let (vt, mut s) = slave_with(cfg);
    let m = arm.apparent_mass_kg(&[0.0; 3], &Vec3::z());
    let (k, d, step) = (200.0, 2.0, 0.004);
    // The 1 kHz zero-order hold delays the spring by T/2, which acts as a damping of −K T/2.
    let t_servo = 1e-3;
    let d_eff = d - k * t_servo / 2.0;
    let wn = (k / m).sqrt();
    let zeta = d_eff / (2.0 * (k * m).sqrt());
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    let target = home + Vec3::new(0.0, 0.0, step);
    let states = run(&vt, &mut s, hold(target, k, d), 1500);
    let z: Vec<f64> = states.iter().map(|st| st.position_m.z - home.z).collect();
    // First peak.
    let (i_peak, z_peak) = z
        .iter()
        .copied()
        .enumerate()
        .fold((0, f64::MIN), |b, (i, v)| if v > b.1 { (i, v) } else { b });
    let t_peak = (i_peak as f64 + 1.0) * t_servo;
    let overshoot = (z_peak - step) / step;
    let expected_overshoot = (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
    let expected_t_peak = std::f64::consts::PI / wd;
    assert!(
        (t_peak - expected_t_peak).abs() < 0.05 * expected_t_peak + t_servo,
        "peak at {t_peak} s, expected {expected_t_peak} s"
    );
    assert!(
        (overshoot - expected_overshoot).abs() < 0.1 * expected_overshoot,
        "overshoot {overshoot}, expected {expected_overshoot}"
    );
    // Converges to the setpoint to the encoder resolution.
    let last = states.last().unwrap();
    // (Without friction the quantised loop keeps a limit cycle of about one count.)
    let res = s.info().position_resolution_m;
    assert!(
        (last.position_m - target).norm() <= 2.0 * res,
        "{:?}",
        last.position_m - target
    );
}

#[test]
fn applied_force_never_exceeds_the_peak_and_ramps_down_to_the_continuous_force() {
    let (vt, mut s) = slave();
    let info = s.info().clone();
    let (peak, cont) = (info.peak_force_n, info.continuous_force_n);
    let t_p = s.config().thermal_peak_time_s;
    // Push into the plate top beside the holes: the demand (35 N) far exceeds the peak.
    let over_plate = Vec3::new(0.0, -0.049, 0.0);
    s.teleport(&over_plate).unwrap();
    let below = Vec3::new(0.0, -0.085, 0.0);
    let states = run(&vt, &mut s, hold(below, 1000.0, 0.0), 30_000);
    let forces: Vec<f64> = states.iter().map(|st| st.applied_force_n.norm()).collect();
    assert!(forces.iter().all(|&f| f <= peak * (1.0 + 1e-12)));
    assert!(
        forces.iter().any(|&f| f >= peak * (1.0 - 1e-3)),
        "the peak is reached"
    );
    // The limit F_lim = F_c + u never steps: per period it drops by at most (F_p − F_c) dt / t_p.
    let per_tick = (peak - cont) * 1e-3 / t_p;
    let steepest = forces.windows(2).map(|w| w[0] - w[1]).fold(0.0, f64::max);
    assert!(
        steepest <= per_tick * (1.0 + 1e-6),
        "{steepest} N in one period"
    );
    // Near F_c, du/dt = −(2 F_c u + u²)(F_p − F_c)/H_max ≤ −2 F_c (F_p − F_c) u / H_max, so after
    // t seconds u ≤ (F_p − F_c) exp(−2 F_c (F_p − F_c) t / H_max).
    let h_max = (peak * peak - cont * cont) * t_p;
    let u_bound = (peak - cont) * (-2.0 * cont * (peak - cont) * 30.0 / h_max).exp();
    let last = states.last().unwrap();
    let u = last.applied_force_n.norm() - cont;
    assert!(
        u >= -1e-9 && u <= u_bound,
        "{u} N above continuous, bound {u_bound}"
    );
    assert!(last.saturated);
    assert!(s.thermal_used_fraction() > 0.98);
}

#[test]
fn the_peg_cannot_pass_through_the_plate() {
    // The world's contact force, to check it against the motors' push.
    let (vt, mut s) = slave_with(SimSlaveConfig {
        contact_sensing: ContactSensing::Truth,
        ..SimSlaveConfig::default()
    });
    let world = *s.world();
    let k_c = world.contact.stiffness_n_per_m;
    let peak = s.info().peak_force_n;
    s.teleport(&Vec3::new(0.01, -0.045, 0.01)).unwrap();
    // Drive down hard: 3500 N/m towards 60 mm below the top.
    let states = run(
        &vt,
        &mut s,
        hold(Vec3::new(0.01, -0.11, 0.01), 3500.0, 10.0),
        3000,
    );
    let top = world.plate_top_y_m();
    let deepest = states
        .iter()
        .map(|st| top - st.position_m.y)
        .fold(f64::MIN, f64::max);
    let impact_mps = states
        .iter()
        .filter(|st| st.position_m.y > top)
        .map(|st| -st.velocity_mps.y)
        .fold(0.0, f64::max);
    // A spring k under a force ≤ F hit at speed v by a mass m sinks at most
    // δ = F/k + √((F/k)² + m v²/k) ≤ 2F/k + v √(m/k); plus one encoder count.
    let q = s.arm_state().q;
    let m = s.config().arm.apparent_mass_kg(&q, &Vec3::y());
    let bound = 2.0 * peak / k_c + impact_mps * (m / k_c).sqrt() + s.info().position_resolution_m;
    assert!(
        deepest < bound,
        "sank {deepest} m, bound {bound} m (impact at {impact_mps} m/s)"
    );
    assert!(deepest < 0.0025);
    // At rest the plate carries what the motors push: contact force = applied force. (The
    // default report is that estimate itself; see `the_default_contact_force_is_the_estimate`.)
    let last = states.last().unwrap();
    assert!(
        (last.contact_force_n + last.applied_force_n).norm() < 0.05,
        "{:?} vs {:?}",
        last.contact_force_n,
        last.applied_force_n
    );
    assert!(last.contact_force_n.y > 1.0);
}

#[test]
fn the_default_contact_force_is_the_estimate_the_hardware_makes_not_the_truth() {
    // In free space, accelerating: no true contact, but the estimate −F_applied is what the
    // hardware (no force sensor) would report, and what the simulator reports by default.
    let (vt, mut s) = slave();
    let start = s.read().unwrap().position_m;
    let states = run(
        &vt,
        &mut s,
        hold(start + Vec3::new(0.02, 0.0, 0.0), 300.0, 2.0),
        50,
    );
    let moving = states
        .iter()
        .find(|st| st.applied_force_n.norm() > 0.5)
        .expect("the arm is pushed");
    assert_eq!(moving.contact_force_n, -moving.applied_force_n);
    let (vt, mut t) = slave_with(SimSlaveConfig {
        contact_sensing: ContactSensing::Truth,
        ..SimSlaveConfig::default()
    });
    let states = run(
        &vt,
        &mut t,
        hold(start + Vec3::new(0.02, 0.0, 0.0), 300.0, 2.0),
        50,
    );
    assert!(states.iter().all(|st| st.contact_force_n == Vec3::zeros()));
}

#[test]
fn an_aligned_peg_slides_into_the_hole_and_a_misaligned_one_does_not() {
    let world = WorldConfig::default();
    let c = world.hole_centre_m(1);
    for (offset_m, enters) in [(0.0, true), (0.0008, true), (0.003, false)] {
        let (vt, mut s) = slave();
        s.teleport(&(c + Vec3::new(offset_m, 0.01, 0.0))).unwrap();
        let goal = c + Vec3::new(offset_m, -0.018, 0.0);
        let states = run(&vt, &mut s, hold(goal, 800.0, 8.0), 1500);
        let y = states.last().unwrap().position_m.y;
        if enters {
            assert!(
                y < world.plate_top_y_m() - 0.015,
                "offset {offset_m}: y {y}"
            );
            let rho = world.horizontal_distance_m(&s.true_position_m(), 1);
            assert!(
                rho <= world.clearance_m() + 0.3e-3,
                "offset {offset_m}: ρ {rho}"
            );
        } else {
            assert!(
                y > world.plate_top_y_m() - 0.001,
                "offset {offset_m}: y {y}"
            );
        }
    }
}

#[test]
fn measured_position_round_trips_through_the_kinematics_to_the_encoder_resolution() {
    let (_vt, mut s) = slave();
    let res = s.info().position_resolution_m;
    let k = s.config().arm.kinematics;
    for p in [
        Vec3::new(0.0, -0.03, 0.0),
        Vec3::new(0.1, 0.05, -0.05),
        Vec3::new(-0.15, -0.1, 0.08),
        Vec3::new(0.03, -0.07, 0.03),
    ] {
        s.teleport(&p).unwrap();
        let st = s.read().unwrap();
        // Each joint is off by at most half a count Δq = res / l; at the tip that is at most
        // (r / l1 + 1 + 1) res / 2 ≤ 2 res.
        assert!(
            (st.position_m - p).norm() <= 2.0 * res,
            "{p:?}: {:?}",
            st.position_m - p
        );
        let q = k.inverse(&st.position_m).unwrap();
        for (a, b) in q.iter().zip(st.joint_rad.iter()) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}

#[test]
fn bad_commands_are_refused_and_never_reach_the_motors() {
    let vt = VirtualTime::new();
    let mut s = SimSlave::new(
        SimSlaveConfig::default(),
        WorldConfig::default(),
        vt.shared(),
    )
    .unwrap();
    let p0 = s.true_position_m();
    let push = SlaveCommand::Impedance(ImpedanceCommand::force(Vec3::new(0.0, 2.0, 0.0)));
    assert_eq!(
        s.command(&push).map_err(|e| e.kind),
        Err(ErrorKind::NotEnabled)
    );
    s.open().unwrap();
    s.calibrate().unwrap();
    assert_eq!(
        s.command(&push).map_err(|e| e.kind),
        Err(ErrorKind::NotEnabled)
    );
    s.enable().unwrap();
    let mut nan = ImpedanceCommand::hold(p0, Vec3::repeat(500.0), Vec3::repeat(5.0));
    nan.velocity_mps.z = f64::NAN;
    let too_strong = ImpedanceCommand::force(Vec3::new(0.0, 0.0, 9.0));
    let too_stiff = ImpedanceCommand::hold(
        p0 + Vec3::new(0.01, 0.0, 0.0),
        Vec3::repeat(5000.0),
        Vec3::zeros(),
    );
    for (c, kind) in [
        (nan, ErrorKind::InvalidCommand),
        (too_strong, ErrorKind::LimitExceeded),
        (too_stiff, ErrorKind::LimitExceeded),
    ] {
        assert_eq!(
            s.command(&SlaveCommand::Impedance(c)).map_err(|e| e.kind),
            Err(kind)
        );
        vt.advance_by(50 * MS);
        let st = s.read().unwrap();
        assert_eq!(st.applied_force_n, Vec3::zeros());
    }
    assert_eq!(s.true_position_m(), p0);
    assert_eq!(s.counters().accepted, 0);
    assert_eq!(s.counters().refused, 5);

    let mut m = SimMaster::new(SimMasterConfig::default(), vt.shared()).unwrap();
    let f = MasterCommand {
        force_n: Vec3::new(0.0, 0.5, 0.0),
    };
    assert_eq!(
        m.command(&f).map_err(|e| e.kind),
        Err(ErrorKind::NotEnabled)
    );
    m.start().unwrap();
    let x0 = m.true_position_m();
    for (c, kind) in [
        (Vec3::new(f64::NAN, 0.0, 0.0), ErrorKind::InvalidCommand),
        (Vec3::new(0.0, 3.4, 0.0), ErrorKind::LimitExceeded),
    ] {
        assert_eq!(
            m.command(&MasterCommand { force_n: c }).map_err(|e| e.kind),
            Err(kind)
        );
        vt.advance_by(50 * MS);
        assert_eq!(m.read().unwrap().force_n, Vec3::zeros());
    }
    assert_eq!(m.true_position_m(), x0);
}

#[test]
fn master_force_is_felt_by_the_hand_as_a_deflection_and_limited_to_the_continuous_budget() {
    use reprise_sim::{HandCommand, HandDriver, StylusSense};
    struct Still(Vec3);
    impl HandDriver for Still {
        fn step(&mut self, _t: f64, _s: &StylusSense) -> HandCommand {
            HandCommand {
                grip: true,
                target_m: self.0,
                ..HandCommand::default()
            }
        }
    }
    let vt = VirtualTime::new();
    let cfg = SimMasterConfig::default();
    let x0 = Vec3::new(0.0, 0.0, 0.0);
    let mut m = SimMaster::new(
        SimMasterConfig {
            initial_position_m: Some(x0),
            ..cfg.clone()
        },
        vt.shared(),
    )
    .unwrap()
    .with_driver(Box::new(Still(x0)));
    m.start().unwrap();
    let f = Vec3::new(0.0, 0.0, 0.6); // below the continuous limit: never limited
    m.command(&MasterCommand { force_n: f }).unwrap();
    vt.advance_by(2000 * MS);
    let st = m.read().unwrap();
    // Static equilibrium: K_h (x_h − x) + F = friction (|·| ≤ coulomb)  ⇒  x − x_h ≈ F / K_h.
    let expected = f / cfg.hand_stiffness_n_per_m;
    assert!(
        (m.true_position_m() - x0 - expected).norm()
            <= cfg.coulomb_n / cfg.hand_stiffness_n_per_m + 1e-9
    );
    assert_eq!(st.force_n, f);
    // The peak force: thermal budget limits it after t* and holds F_cont.
    m.command(&MasterCommand {
        force_n: Vec3::new(0.0, 0.0, 3.3),
    })
    .unwrap();
    // The limit ramps to F_c: u ≤ (F_p − F_c) exp(−2 F_c (F_p − F_c) t / H_max) after t = 60 s.
    for _ in 0..60 {
        vt.advance_by(1000 * MS);
        m.read().unwrap();
    }
    let st = m.read().unwrap();
    assert!((st.force_n.norm() - cfg.info.continuous_force_n).abs() < 1e-3);
    assert!(m.thermal_used_fraction() > 0.99);
}
