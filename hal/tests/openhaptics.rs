//! The OpenHaptics backend against a stand-in HD library (`tests/fake_hd/fake_hd.c`), built from C
//! with the system C compiler (`reprise_test_support::fake_hd`). Each test loads its own copy of the library, so the
//! tests (and their scheduler threads) are independent.
//!
//! Timing: the fake scheduler runs on wall-clock time, so the tests only assert what holds however
//! late a tick is (they poll with generous deadlines and never measure jitter).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::conformance::{master_suite, slave_suite, SuiteConfig};
use reprise_hal::openhaptics::{
    Axis, AxisMap, OhConfig, OhError, OpenHapticsMaster, OpenHapticsSlave,
};
use reprise_hal::{
    Device, DeviceModel, DeviceRole, DeviceStatus, Error, ErrorKind, ImpedanceCommand, Master,
    MasterCommand, Slave, SlaveCommand, Vec3,
};
use reprise_test_support::fake_hd::{
    Fake, HD_CALIBRATION_ENCODER_RESET, HD_CALIBRATION_NEEDS_MANUAL_INPUT, HD_CALIBRATION_OK, OMNI,
    PREMIUM,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// This test's copy of the stand-in library.
fn fake(test: &str) -> Fake {
    Fake::new(Path::new(env!("CARGO_TARGET_TMPDIR")), test)
}

/// The backend's configuration for `fake`.
fn config(fake: &Fake) -> OhConfig {
    OhConfig {
        library_path: Some(fake.path().to_path_buf()),
        // Generous: a loaded 2-core machine stalls threads for tens of ms.
        watchdog_s: 0.5,
        handshake_timeout_s: 3.0,
        ..OhConfig::default()
    }
}

/// Poll `f` every millisecond until it returns `Some`, for at most `secs`.
fn eventually<T>(secs: f64, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn the_omni_backend_passes_the_hal_conformance_suite() {
    let fake = fake("conf-master");
    let cfg = config(&fake);
    let r = master_suite(
        &mut || OpenHapticsMaster::new(OMNI, &cfg).unwrap(),
        &mut |ns| std::thread::sleep(Duration::from_nanos(ns)),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}

#[test]
fn the_premium_backend_passes_the_hal_conformance_suite() {
    let fake = fake("conf-slave");
    let cfg = config(&fake);
    let r = slave_suite(
        &mut || OpenHapticsSlave::new(PREMIUM, &cfg).unwrap(),
        &mut |ns| std::thread::sleep(Duration::from_nanos(ns)),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}

#[test]
fn millimetres_and_device_axes_become_metres_and_hal_axes_and_forces_go_back() {
    let fake = fake("convert");
    // HAL x = device −z, HAL y = device +y, HAL z = device +x; device origin at y = 0.1 m.
    let cfg = OhConfig {
        axes: AxisMap([Axis::NegZ, Axis::PosY, Axis::PosX]),
        origin_offset_m: [0.0, 0.1, 0.0],
        ..config(&fake)
    };
    fake.set_state(OMNI, [10.0, 20.0, -30.0], [100.0, 0.0, 50.0], true);
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    assert_eq!(m.info().model, DeviceModel::PhantomOmni);
    m.calibrate().unwrap();
    m.enable().unwrap();
    let s = m.read().unwrap();
    assert!(
        (s.position_m - Vec3::new(0.030, 0.120, 0.010)).norm() < 1e-12,
        "{:?}",
        s.position_m
    );
    assert!(
        (s.velocity_mps - Vec3::new(-0.050, 0.0, 0.100)).norm() < 1e-12,
        "{:?}",
        s.velocity_mps
    );
    // The transform's rotation is the identity in device axes: in HAL axes it is R itself.
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0,
    ));
    assert!(
        s.orientation
            .angle_to(&nalgebra::UnitQuaternion::from_rotation_matrix(&r))
            < 1e-9
    );
    // A force along HAL +x is rendered along device −z.
    m.command(&MasterCommand {
        force_n: Vec3::new(0.5, 0.0, 0.0),
    })
    .unwrap();
    let f = eventually(3.0, || {
        let f = fake.force(OMNI);
        (norm(f) > 0.0).then_some(f)
    })
    .unwrap();
    assert!(
        (f[0]).abs() < 1e-12 && (f[1]).abs() < 1e-12 && (f[2] + 0.5).abs() < 1e-12,
        "{f:?}"
    );
    let s = eventually(3.0, || m.read().ok().filter(|s| s.force_n.norm() > 0.0)).unwrap();
    assert!((s.force_n - Vec3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn the_slave_closes_the_impedance_law_in_the_callback_with_the_measured_state() {
    let fake = fake("impedance");
    fake.set_state(PREMIUM, [10.0, -5.0, 0.0], [20.0, 0.0, 0.0], true);
    let mut s = OpenHapticsSlave::open_named(
        PREMIUM,
        &OhConfig {
            encoder_reset: true,
            ..config(&fake)
        },
    )
    .unwrap();
    s.calibrate().unwrap();
    s.enable().unwrap();
    // x = (0.010, −0.005, 0) m, v = (0.02, 0, 0) m/s; K = 100 N/m, D = 5 N·s/m, x_d = 0, F_ff = (0, 0.2, 0).
    let cmd = ImpedanceCommand {
        position_m: Vec3::zeros(),
        velocity_mps: Vec3::zeros(),
        stiffness_n_per_m: Vec3::repeat(100.0),
        damping_ns_per_m: Vec3::repeat(5.0),
        feedforward_n: Vec3::new(0.0, 0.2, 0.0),
    };
    s.command(&SlaveCommand::Impedance(cmd)).unwrap();
    let expected = [100.0 * -0.010 + 5.0 * -0.02, 100.0 * 0.005 + 0.2, 0.0];
    let f = eventually(3.0, || {
        let f = fake.force(PREMIUM);
        (norm(f) > 0.0).then_some(f)
    })
    .unwrap();
    for k in 0..3 {
        assert!((f[k] - expected[k]).abs() < 1e-12, "{f:?} vs {expected:?}");
    }
    // The arm moves: the callback's force follows the new position without a new command.
    fake.set_state(PREMIUM, [-10.0, -5.0, 0.0], [0.0, 0.0, 0.0], true);
    let f = eventually(3.0, || {
        let f = fake.force(PREMIUM);
        ((f[0] - 1.0).abs() < 1e-12).then_some(f)
    });
    assert!(f.is_some(), "force did not follow the measured position");
}

#[test]
fn forces_are_clamped_to_the_peak_the_device_reports() {
    let fake = fake("clamp");
    fake.add(
        "small",
        "PHANTOM Premium 1.5",
        5.0,
        1.0,
        HD_CALIBRATION_ENCODER_RESET,
        0.1,
    );
    fake.set_state("small", [0.0; 3], [0.0; 3], true);
    let mut s = OpenHapticsSlave::open_named(
        "small",
        &OhConfig {
            encoder_reset: true,
            // A long peak time: the thermal ramp moves the limit by < 0.01 N during the test.
            peak_duration_s: 600.0,
            ..config(&fake)
        },
    )
    .unwrap();
    assert_eq!(
        s.info().peak_force_n,
        5.0,
        "the peak comes from HD_NOMINAL_MAX_FORCE"
    );
    assert_eq!(s.info().continuous_force_n, 1.0);
    s.start().unwrap();
    // K·e = 3000 N/m · 0.08 m = 240 N requested along +x.
    let hold = ImpedanceCommand::hold(
        Vec3::new(0.08, 0.0, 0.0),
        Vec3::repeat(3000.0),
        Vec3::zeros(),
    );
    s.command(&SlaveCommand::Impedance(hold)).unwrap();
    let st = eventually(3.0, || {
        s.read().ok().filter(|st| st.applied_force_n.norm() > 0.0)
    })
    .unwrap();
    assert!(
        (st.applied_force_n - Vec3::new(5.0, 0.0, 0.0)).norm() < 1e-2
            && st.applied_force_n.norm() <= 5.0,
        "{:?}",
        st.applied_force_n
    );
    assert!(st.saturated);
    assert_eq!(
        st.contact_force_n, -st.applied_force_n,
        "without a force sensor the contact force is the impedance estimate"
    );
    let f = fake.force("small");
    assert!(
        (norm(f) - 5.0).abs() < 1e-2 && norm(f) <= 5.0 && f[0] > 0.0,
        "{f:?}"
    );
    assert_eq!(
        fake.int_of("fakehd_over_max_count", "small"),
        0,
        "the device never saw a force above its peak"
    );
}

/// Command `f_n` along y on an opened master until `until` holds for the rendered force norm;
/// the norms seen, in order.
fn push_until(
    m: &mut OpenHapticsMaster,
    f_n: f64,
    secs: f64,
    until: impl Fn(f64) -> bool,
) -> Vec<f64> {
    m.command(&MasterCommand {
        force_n: Vec3::new(0.0, f_n, 0.0),
    })
    .unwrap();
    let mut seen = Vec::new();
    let mut last_seq = 0;
    let done = eventually(secs, || {
        let s = m.read().ok()?;
        if s.stamp.seq != last_seq && s.force_n.norm() > 0.0 {
            last_seq = s.stamp.seq;
            seen.push(s.force_n.norm());
        }
        seen.last().copied().filter(|&n| until(n))
    });
    assert!(done.is_some(), "never reached: {:?}", seen.last());
    seen
}

#[test]
fn the_force_limit_ramps_from_peak_to_continuous_as_the_motors_heat() {
    let fake = fake("thermal");
    fake.set_state(OMNI, [0.0; 3], [0.0; 3], true);
    let cfg = OhConfig {
        peak_duration_s: 0.2,
        ..config(&fake)
    };
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    m.start().unwrap();
    // 3.0 N against 3.3 N peak, 0.88 N continuous: full force first, then the limit ramps down
    // towards 0.88 N and never below it.
    let seen = push_until(&mut m, 3.0, 10.0, |n| n < 0.88 + 0.05);
    assert!(
        (seen[0] - 3.0).abs() < 1e-9,
        "full force first: {}",
        seen[0]
    );
    assert!(seen.iter().all(|&n| n >= 0.88 - 1e-9), "{seen:?}");
    // No step: between two published samples (a few ticks apart at most under load) the limit
    // moves by at most (F_p − F_c)(F_p² − F_c²) dt / H_max = (F_p − F_c) dt / t_p per tick.
    let per_tick = (3.3 - 0.88) * 1e-3 / 0.2;
    let steepest = seen.windows(2).map(|w| w[0] - w[1]).fold(0.0, f64::max);
    assert!(steepest < 50.0 * per_tick, "{steepest} N in one sample");
    // Heat is kept across close and open: the reopened device does not start cold.
    m.close().unwrap();
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    m.start().unwrap();
    let seen = push_until(&mut m, 3.0, 3.0, |_| true);
    assert!(
        seen[0] < 2.0,
        "a reopened warm device renders {} N",
        seen[0]
    );
}

#[test]
fn the_reported_motor_temperature_derates_the_force_from_the_first_tick() {
    let fake = fake("motortemp");
    fake.set_state(OMNI, [0.0; 3], [0.0; 3], true);
    fake.set_motor_temperature(OMNI, 1.0);
    let mut m = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap();
    assert_eq!(m.report().unwrap().motor_temperature, vec![1.0; 3]);
    m.start().unwrap();
    let seen = push_until(&mut m, 3.0, 3.0, |_| true);
    assert!((seen[0] - 0.88).abs() < 1e-9, "hot motors: {} N", seen[0]);
}

#[test]
fn warm_motors_fill_the_budget_so_a_disable_and_enable_does_not_bring_the_peak_back() {
    let fake = fake("warm");
    fake.set_state(OMNI, [0.0; 3], [0.0; 3], true);
    let mut m = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap();
    m.start().unwrap();
    fake.inject_error(0x0200); // HD_WARM_MOTORS
    let e = eventually(3.0, || m.read().err()).expect("the fault is reported");
    assert_eq!(e.kind(), ErrorKind::DeviceFault);
    m.disable().unwrap();
    m.enable().unwrap();
    // Full budget: the continuous force, cooling back up at (F_c²/H_max)(F_p − F_c) N/s.
    let seen = push_until(&mut m, 3.0, 3.0, |_| true);
    assert!(
        seen[0] < 0.88 + 0.05,
        "{} N right after warm motors",
        seen[0]
    );
}

#[test]
fn the_device_limits_are_read_and_missing_optional_parameters_fall_back_with_a_warning() {
    let fake = fake("identity");
    fake.set_workspace(PREMIUM, [-100.0, -50.0, -20.0, 120.0, 60.0, 40.0]);
    fake.set_limits(PREMIUM, 2.0, 0.01, 6, 6);
    fake.set_missing(PREMIUM, 0x2504); // HD_DEVICE_SERIAL_NUMBER
    fake.set_missing(PREMIUM, 0x2604); // HD_NOMINAL_MAX_CONTINUOUS_FORCE
    let s = OpenHapticsSlave::open_named(PREMIUM, &config(&fake)).unwrap();
    let i = s.info();
    assert!((i.workspace_min_m - Vec3::new(-0.100, -0.050, -0.020)).norm() < 1e-12);
    assert!((i.workspace_max_m - Vec3::new(0.120, 0.060, 0.040)).norm() < 1e-12);
    assert!((i.max_stiffness_n_per_m - 2000.0).abs() < 1e-9);
    assert!((i.max_damping_ns_per_m - 10.0).abs() < 1e-9);
    assert!(i.has_gimbal, "6 input DOF sense the orientation");
    assert_eq!(i.continuous_force_n, 1.4, "the published Premium figure");
    assert_eq!(i.serial, "");
    let r = s.report().unwrap();
    assert_eq!((r.input_dof, r.output_dof), (6, 6));
    assert_eq!(r.model, "PHANTOM Premium 1.5");
    assert_eq!(r.calibration_styles, vec!["encoder-reset"]);
    let w = r.warnings.join("\n");
    assert!(
        w.contains("HD_DEVICE_SERIAL_NUMBER")
            && w.contains("HD_NOMINAL_MAX_CONTINUOUS_FORCE")
            && w.contains("1.4 N"),
        "{w}"
    );
    assert_eq!(r.warnings.len(), 2, "{w}");
}

#[test]
fn the_probe_reports_the_device_and_its_servo_rate_with_the_motors_off() {
    let fake = fake("probe");
    let p = reprise_hal::openhaptics::probe(OMNI, DeviceRole::Master, &config(&fake), 0.3).unwrap();
    assert_eq!(p.report.info.role, DeviceRole::Master);
    assert_eq!(p.report.model, "PHANTOM Omni");
    assert_eq!(p.report.serial, "FAKE-0001");
    assert_eq!(p.report.calibration_state, "ok");
    assert!(p.servo_ticks > 0 && p.servo_rate_hz > 0.0, "{p:?}");
    assert!(p.hd_error.is_none(), "{p:?}");
    assert!(!fake.motors_on(OMNI));
    assert_eq!(
        fake.int_of("fakehd_device_initialized", OMNI),
        0,
        "closed again"
    );
}

#[test]
fn every_hd_error_the_callback_sees_is_a_fault_of_the_mapped_kind_until_disabled() {
    let fake = fake("errors");
    let mut m = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap();
    m.start().unwrap();
    let cases = [
        (0x0302, ErrorKind::CommunicationLost), // HD_COMM_ERROR
        (0x0300, ErrorKind::DeviceFault),       // HD_DEVICE_FAULT
        (0x0304, ErrorKind::Timing),            // HD_TIMER_ERROR
        (0x0200, ErrorKind::DeviceFault),       // HD_WARM_MOTORS
        (0x0201, ErrorKind::DeviceFault),       // HD_EXCEEDED_MAX_FORCE
        (0x0202, ErrorKind::DeviceFault),       // HD_EXCEEDED_MAX_FORCE_IMPULSE
        (0x0203, ErrorKind::DeviceFault),       // HD_EXCEEDED_MAX_VELOCITY
        (0x0204, ErrorKind::DeviceFault),       // HD_FORCE_ERROR
        (0x0402, ErrorKind::Timing),            // HD_FRAME_ERROR
    ];
    for (code, kind) in cases {
        assert!(
            fake.motors_on(OMNI),
            "motors on before injecting 0x{code:04x}"
        );
        fake.inject_error(code);
        let e = eventually(3.0, || m.read().err())
            .unwrap_or_else(|| panic!("0x{code:04x} never reported"));
        assert_eq!(e.kind(), kind, "0x{code:04x}: {e}");
        assert!(
            matches!(e, OhError::Fault { code: c, .. } if c == code),
            "{e:?}"
        );
        assert_eq!(m.status(), DeviceStatus::Fault(kind));
        let c = m.command(&MasterCommand::zero());
        assert_eq!(
            c.map_err(|e| e.kind()),
            Err(kind),
            "command refused while faulted"
        );
        assert!(
            eventually(3.0, || (!fake.motors_on(OMNI)).then_some(())).is_some(),
            "motors cut"
        );
        m.disable().unwrap();
        assert_eq!(
            m.status(),
            DeviceStatus::Calibrated,
            "disable clears the fault"
        );
        m.read().unwrap();
        m.enable().unwrap();
    }
}

#[test]
fn a_stuck_callback_trips_the_watchdog_and_the_device_recovers_once_it_runs_again() {
    let fake = fake("watchdog");
    let cfg = OhConfig {
        watchdog_s: 0.05,
        ..config(&fake)
    };
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    m.start().unwrap();
    std::thread::sleep(Duration::from_millis(150)); // past the start-up grace
    let ticks = fake.global("fakehd_ticks");
    fake.stall(1500);
    let e = eventually(1.2, || m.read().err()).expect("the stall was not detected");
    assert_eq!(e.kind(), ErrorKind::Timing, "{e}");
    assert_eq!(m.status(), DeviceStatus::Fault(ErrorKind::Timing));
    assert_eq!(
        m.command(&MasterCommand::zero()).map_err(|e| e.kind()),
        Err(ErrorKind::Timing)
    );
    // Still stuck: clearing the fault does not hide the stall.
    m.disable().unwrap();
    assert!(eventually(1.0, || m.read().err()).is_some());
    // Once the scheduler runs again, disable + enable brings the device back.
    assert!(eventually(5.0, || (fake.global("fakehd_ticks") > ticks + 5)
        .then_some(()))
    .is_some());
    m.disable().unwrap();
    m.enable().unwrap();
    assert!(eventually(3.0, || m.read().ok()).is_some());
}

#[test]
fn the_scheduler_starts_with_the_first_device_and_stops_with_the_last() {
    let fake = fake("scheduler");
    let cfg = config(&fake);
    assert!(!fake.scheduler_running());
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    assert!(fake.scheduler_running() && m.scheduler_running());
    assert_eq!(fake.callbacks(), 1);
    assert!(!fake.motors_on(OMNI), "motors stay off until enable");
    let mut s = OpenHapticsSlave::open_named(PREMIUM, &cfg).unwrap();
    assert_eq!(fake.callbacks(), 2);
    let before = m.read().unwrap().stamp.seq;
    assert!(
        eventually(3.0, || m.read().ok().filter(|st| st.stamp.seq > before)).is_some(),
        "master runs on"
    );
    m.start().unwrap();
    assert!(fake.motors_on(OMNI));
    m.close().unwrap();
    assert_eq!(
        fake.int_of("fakehd_device_initialized", OMNI),
        0,
        "hdDisableDevice on close"
    );
    assert!(fake.scheduler_running());
    assert_eq!(fake.callbacks(), 1);
    let before = s.read().unwrap().stamp.seq;
    assert!(
        eventually(3.0, || s.read().ok().filter(|st| st.stamp.seq > before)).is_some(),
        "slave runs on"
    );
    s.close().unwrap();
    assert!(!fake.scheduler_running());
    assert_eq!(fake.callbacks(), 0);
    // And a device can be opened again.
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    assert!(fake.scheduler_running());
    m.close().unwrap();
    assert!(!fake.scheduler_running());
}

#[test]
fn buttons_and_the_inkwell_switch_are_read() {
    let fake = fake("buttons");
    let mut m = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap();
    fake.set_buttons(OMNI, 0b10, 1);
    let s = eventually(3.0, || m.read().ok().filter(|s| s.buttons.0 != 0)).unwrap();
    assert!(s.buttons.secondary() && !s.buttons.primary() && s.in_inkwell);
    fake.set_buttons(OMNI, 0b01, 0);
    let s = eventually(3.0, || m.read().ok().filter(|s| s.buttons.primary())).unwrap();
    assert!(!s.buttons.secondary() && !s.in_inkwell);
    // Read as a boolean: the stand-in faults an hdGetIntegerv on it with HD_INVALID_INPUT_TYPE.
    std::thread::sleep(Duration::from_millis(20));
    assert!(m.read().is_ok() && m.latched_fault().is_none());
    m.close().unwrap();
    // Configured the other way round, the same switch reads the other way.
    let mut m = OpenHapticsMaster::open_named(
        OMNI,
        &OhConfig {
            inkwell_inverted: true,
            ..config(&fake)
        },
    )
    .unwrap();
    let s = eventually(3.0, || m.read().ok().filter(|s| s.stamp.seq > 2)).unwrap();
    assert!(s.in_inkwell, "stylus out, inverted reading");
}

#[test]
fn calibration_asks_for_the_inkwell_or_the_reset_position_until_given() {
    let fake = fake("calibration");
    fake.set_calibration(OMNI, HD_CALIBRATION_NEEDS_MANUAL_INPUT);
    let mut m = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap();
    let e = m.calibrate().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotCalibrated);
    assert!(e.to_string().contains("inkwell"), "{e}");
    // Enabling before a successful calibration is a step out of order (the HAL's lifecycle).
    assert_eq!(
        m.enable().map_err(|e| e.kind()),
        Err(ErrorKind::InvalidState)
    );
    fake.set_buttons(OMNI, 0, 1); // stylus in the inkwell
    m.calibrate().unwrap();
    assert_eq!(m.status(), DeviceStatus::Calibrated);
    assert!(fake.int_of("fakehd_calibration_updates", OMNI) >= 1);

    fake.set_calibration(PREMIUM, HD_CALIBRATION_NEEDS_MANUAL_INPUT);
    let mut s = OpenHapticsSlave::open_named(PREMIUM, &config(&fake)).unwrap();
    let e = s.calibrate().unwrap_err();
    assert!(e.to_string().contains("reset pose"), "{e}");
    assert_eq!(
        fake.int_of("fakehd_calibration_updates", PREMIUM),
        0,
        "no encoder reset unless asked"
    );
    s.close().unwrap();
    let mut s = OpenHapticsSlave::open_named(
        PREMIUM,
        &OhConfig {
            encoder_reset: true,
            ..config(&fake)
        },
    )
    .unwrap();
    assert_eq!(
        fake.int_of("fakehd_calibration_updates", PREMIUM),
        1,
        "the encoder reset runs in open"
    );
    assert_eq!(
        fake.int_of("fakehd_resets_while_running", PREMIUM),
        0,
        "before the servo loop runs"
    );
    assert_eq!(s.report().unwrap().calibration_state, "ok");
    s.calibrate().unwrap();
    assert_eq!(fake.int_of("fakehd_calibration_updates", PREMIUM), 1);
    let _ = HD_CALIBRATION_OK;
}

#[test]
fn a_missing_library_is_unavailable_and_says_where_it_looked_and_how_to_point_at_it() {
    let cfg = OhConfig {
        library_path: Some(PathBuf::from("/nonexistent/reprise/libHD.so")),
        ..OhConfig::default()
    };
    let e = OpenHapticsMaster::new(OMNI, &cfg).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unavailable);
    let msg = e.to_string();
    assert!(
        msg.contains("/nonexistent/reprise/libHD.so") && msg.contains("REPRISE_HD_LIBRARY"),
        "{msg}"
    );
}

#[test]
fn a_library_without_the_hd_functions_is_unavailable() {
    let cfg = OhConfig {
        library_path: Some(PathBuf::from("libm.so.6")),
        ..OhConfig::default()
    };
    let e = OpenHapticsSlave::new(PREMIUM, &cfg).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unavailable);
    assert!(e.to_string().contains("hdInitDevice"), "{e}");
}

#[test]
fn an_unknown_device_name_is_unavailable_with_a_hint_and_init_failures_keep_their_kind() {
    let fake = fake("names");
    let e = OpenHapticsMaster::open_named("no-such-device", &config(&fake)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unavailable);
    assert!(e.to_string().contains("Touch Setup"), "{e}");
    fake.call_u("fakehd_fail_next_init", 0x0302); // HD_COMM_ERROR while initialising
    let e = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::CommunicationLost, "{e}");
    assert!(!fake.scheduler_running());
    // The failure left nothing behind: the device opens now.
    let mut m = OpenHapticsMaster::open_named(OMNI, &config(&fake)).unwrap();
    m.close().unwrap();
}

#[test]
fn a_configuration_with_an_improper_axis_map_is_refused() {
    let fake = fake("badaxes");
    let cfg = OhConfig {
        axes: AxisMap([Axis::NegX, Axis::PosY, Axis::PosZ]),
        ..config(&fake)
    };
    let e = OpenHapticsMaster::new(OMNI, &cfg).unwrap_err();
    assert!(matches!(e, OhError::Config(_)), "{e:?}");
}
