//! The OpenHaptics backend against a stand-in HD library (`tests/fake_hd/fake_hd.c`), built from C
//! by this test with the system C compiler. Each test loads its own copy of the library, so the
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
    Device, DeviceModel, DeviceStatus, Error, ErrorKind, ImpedanceCommand, Master, MasterCommand,
    Slave, SlaveCommand, Vec3,
};
use std::ffi::{c_char, c_double, c_int, c_long, c_uint, CString};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const OMNI: &str = "omni";
const PREMIUM: &str = "premium";
const HD_CALIBRATION_ENCODER_RESET: c_int = 1;
const HD_CALIBRATION_INKWELL: c_int = 4;
const HD_CALIBRATION_OK: c_uint = 0x5000;
const HD_CALIBRATION_NEEDS_MANUAL_INPUT: c_uint = 0x5002;

/// Compile the fake library once per test binary.
fn built() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fake_hd/fake_hd.c");
        let dir =
            Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fake_hd-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("libfakehd.so");
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
        let status = std::process::Command::new(&cc)
            .args(["-shared", "-fPIC", "-O1", "-pthread", "-Wall", "-o"])
            .arg(&out)
            .arg(&src)
            .arg("-lm")
            .status()
            .unwrap_or_else(|e| {
                panic!("cannot run the C compiler `{cc}` to build the fake HD library: {e}")
            });
        assert!(status.success(), "building {} failed", src.display());
        out
    })
}

/// One test's private copy of the fake library, with its control functions.
struct Fake {
    path: PathBuf,
    lib: libloading::Library,
}

impl Fake {
    fn new(test: &str) -> Self {
        let path = built().with_file_name(format!("libfakehd-{test}.so"));
        std::fs::copy(built(), &path).unwrap();
        // SAFETY: the fake library's initialisers are the C runtime's only.
        let lib = unsafe { libloading::Library::new(&path) }.unwrap();
        let fake = Self { path, lib };
        fake.add(
            OMNI,
            "PHANTOM Omni",
            3.3,
            0.88,
            HD_CALIBRATION_INKWELL,
            0.05,
        );
        fake.add(
            PREMIUM,
            "PHANTOM Premium 1.5",
            8.5,
            1.4,
            HD_CALIBRATION_ENCODER_RESET,
            0.1,
        );
        fake
    }

    fn config(&self) -> OhConfig {
        OhConfig {
            library_path: Some(self.path.clone()),
            // Generous: a loaded 2-core machine stalls threads for tens of ms.
            watchdog_s: 0.5,
            handshake_timeout_s: 3.0,
            ..OhConfig::default()
        }
    }

    fn sym<T: Copy>(&self, name: &str) -> T {
        // SAFETY: every caller names a fakehd_* function with the C prototype given as `T`
        // (see fake_hd.c); the library outlives the call since `self` owns it.
        unsafe { *self.lib.get::<T>(name.as_bytes()).unwrap() }
    }

    fn add(&self, name: &str, model: &str, max: f64, cont: f64, styles: c_int, mass: f64) {
        let f: unsafe extern "C" fn(
            *const c_char,
            *const c_char,
            c_double,
            c_double,
            c_int,
            c_double,
        ) = self.sym("fakehd_add_device");
        let (n, m) = (CString::new(name).unwrap(), CString::new(model).unwrap());
        // SAFETY: NUL-terminated strings alive for the call; the fake copies them.
        unsafe { f(n.as_ptr(), m.as_ptr(), max, cont, styles, mass) }
    }

    fn set_state(&self, name: &str, pos_mm: [f64; 3], vel_mm_s: [f64; 3], hold: bool) {
        let f: unsafe extern "C" fn(*const c_char, *const c_double, *const c_double, c_int) =
            self.sym("fakehd_set_state");
        let n = CString::new(name).unwrap();
        // SAFETY: both arrays hold the 3 doubles the fake reads.
        unsafe {
            f(
                n.as_ptr(),
                pos_mm.as_ptr(),
                vel_mm_s.as_ptr(),
                c_int::from(hold),
            )
        }
    }

    fn force(&self, name: &str) -> [f64; 3] {
        let f: unsafe extern "C" fn(*const c_char, *mut c_double) = self.sym("fakehd_get_force");
        let n = CString::new(name).unwrap();
        let mut out = [0.0; 3];
        // SAFETY: `out` holds the 3 doubles the fake writes.
        unsafe { f(n.as_ptr(), out.as_mut_ptr()) };
        out
    }

    fn int_of(&self, func: &str, name: &str) -> c_int {
        let f: unsafe extern "C" fn(*const c_char) -> c_int = self.sym(func);
        let n = CString::new(name).unwrap();
        // SAFETY: a NUL-terminated string alive for the call.
        unsafe { f(n.as_ptr()) }
    }

    fn motors_on(&self, name: &str) -> bool {
        self.int_of("fakehd_force_enabled", name) == 1
    }

    fn set_buttons(&self, name: &str, buttons: c_int, inkwell: c_int) {
        let f: unsafe extern "C" fn(*const c_char, c_int, c_int) = self.sym("fakehd_set_buttons");
        let n = CString::new(name).unwrap();
        // SAFETY: a NUL-terminated string alive for the call.
        unsafe { f(n.as_ptr(), buttons, inkwell) }
    }

    fn set_calibration(&self, name: &str, status: c_uint) {
        let f: unsafe extern "C" fn(*const c_char, c_uint) = self.sym("fakehd_set_calibration");
        let n = CString::new(name).unwrap();
        // SAFETY: a NUL-terminated string alive for the call.
        unsafe { f(n.as_ptr(), status) }
    }

    fn call_u(&self, func: &str, v: c_uint) {
        let f: unsafe extern "C" fn(c_uint) = self.sym(func);
        // SAFETY: plain value argument.
        unsafe { f(v) }
    }

    fn inject_error(&self, code: c_uint) {
        self.call_u("fakehd_inject_error", code);
    }

    fn stall(&self, ms: c_int) {
        let f: unsafe extern "C" fn(c_int) = self.sym("fakehd_stall_callback");
        // SAFETY: plain value argument.
        unsafe { f(ms) }
    }

    fn global(&self, func: &str) -> c_long {
        let f: unsafe extern "C" fn() -> c_long = self.sym(func);
        // SAFETY: no arguments.
        unsafe { f() }
    }

    fn scheduler_running(&self) -> bool {
        let f: unsafe extern "C" fn() -> c_int = self.sym("fakehd_scheduler_running");
        // SAFETY: no arguments.
        unsafe { f() == 1 }
    }

    fn callbacks(&self) -> c_int {
        let f: unsafe extern "C" fn() -> c_int = self.sym("fakehd_callback_count");
        // SAFETY: no arguments.
        unsafe { f() }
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
    let fake = Fake::new("conf-master");
    let cfg = fake.config();
    let r = master_suite(
        &mut || OpenHapticsMaster::new(OMNI, &cfg).unwrap(),
        &mut |ns| std::thread::sleep(Duration::from_nanos(ns)),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}

#[test]
fn the_premium_backend_passes_the_hal_conformance_suite() {
    let fake = Fake::new("conf-slave");
    let cfg = fake.config();
    let r = slave_suite(
        &mut || OpenHapticsSlave::new(PREMIUM, &cfg).unwrap(),
        &mut |ns| std::thread::sleep(Duration::from_nanos(ns)),
        &SuiteConfig::default(),
    );
    assert!(r.is_ok(), "{r:?}");
}

#[test]
fn millimetres_and_device_axes_become_metres_and_hal_axes_and_forces_go_back() {
    let fake = Fake::new("convert");
    // HAL x = device −z, HAL y = device +y, HAL z = device +x; device origin at y = 0.1 m.
    let cfg = OhConfig {
        axes: AxisMap([Axis::NegZ, Axis::PosY, Axis::PosX]),
        origin_offset_m: [0.0, 0.1, 0.0],
        ..fake.config()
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
    let fake = Fake::new("impedance");
    fake.set_state(PREMIUM, [10.0, -5.0, 0.0], [20.0, 0.0, 0.0], true);
    let mut s = OpenHapticsSlave::open_named(
        PREMIUM,
        &OhConfig {
            encoder_reset: true,
            ..fake.config()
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
    let fake = Fake::new("clamp");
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
            ..fake.config()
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
        (st.applied_force_n - Vec3::new(5.0, 0.0, 0.0)).norm() < 1e-9,
        "{:?}",
        st.applied_force_n
    );
    assert!(st.saturated);
    let f = fake.force("small");
    assert!((norm(f) - 5.0).abs() < 1e-9 && f[0] > 0.0, "{f:?}");
    assert_eq!(
        fake.int_of("fakehd_over_max_count", "small"),
        0,
        "the device never saw a force above its peak"
    );
}

#[test]
fn the_continuous_limit_is_enforced_as_a_thermal_budget() {
    let fake = Fake::new("thermal");
    fake.set_state(OMNI, [0.0; 3], [0.0; 3], true);
    let cfg = OhConfig {
        peak_duration_s: 0.2,
        ..fake.config()
    };
    let mut m = OpenHapticsMaster::open_named(OMNI, &cfg).unwrap();
    m.start().unwrap();
    // 3.0 N (peak 3.3, continuous 0.88): allowed for 0.2·(3.3² − 0.88²)/(3.0² − 0.88²) ≈ 0.245 s.
    m.command(&MasterCommand {
        force_n: Vec3::new(0.0, 3.0, 0.0),
    })
    .unwrap();
    let first = eventually(3.0, || m.read().ok().filter(|s| s.force_n.norm() > 0.0)).unwrap();
    assert!(
        (first.force_n.norm() - 3.0).abs() < 1e-9,
        "full force first: {:?}",
        first.force_n
    );
    let cut = eventually(5.0, || {
        m.read()
            .ok()
            .filter(|s| (s.force_n.norm() - 0.88).abs() < 1e-9)
    });
    assert!(
        cut.is_some(),
        "the force was never cut to the continuous limit"
    );
    assert!((norm(fake.force(OMNI)) - 0.88).abs() < 1e-9);
}

#[test]
fn every_hd_error_the_callback_sees_is_a_fault_of_the_mapped_kind_until_disabled() {
    let fake = Fake::new("errors");
    let mut m = OpenHapticsMaster::open_named(OMNI, &fake.config()).unwrap();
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
    let fake = Fake::new("watchdog");
    let cfg = OhConfig {
        watchdog_s: 0.05,
        ..fake.config()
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
    let fake = Fake::new("scheduler");
    let cfg = fake.config();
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
    let fake = Fake::new("buttons");
    let mut m = OpenHapticsMaster::open_named(OMNI, &fake.config()).unwrap();
    fake.set_buttons(OMNI, 0b10, 1);
    let s = eventually(3.0, || m.read().ok().filter(|s| s.buttons.0 != 0)).unwrap();
    assert!(s.buttons.secondary() && !s.buttons.primary() && s.in_inkwell);
    fake.set_buttons(OMNI, 0b01, 0);
    let s = eventually(3.0, || m.read().ok().filter(|s| s.buttons.primary())).unwrap();
    assert!(!s.buttons.secondary() && !s.in_inkwell);
}

#[test]
fn calibration_asks_for_the_inkwell_or_the_reset_position_until_given() {
    let fake = Fake::new("calibration");
    fake.set_calibration(OMNI, HD_CALIBRATION_NEEDS_MANUAL_INPUT);
    let mut m = OpenHapticsMaster::open_named(OMNI, &fake.config()).unwrap();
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
    let mut s = OpenHapticsSlave::open_named(PREMIUM, &fake.config()).unwrap();
    let e = s.calibrate().unwrap_err();
    assert!(e.to_string().contains("reset position"), "{e}");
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
            ..fake.config()
        },
    )
    .unwrap();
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
    let fake = Fake::new("names");
    let e = OpenHapticsMaster::open_named("no-such-device", &fake.config()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unavailable);
    assert!(e.to_string().contains("Touch Setup"), "{e}");
    fake.call_u("fakehd_fail_next_init", 0x0302); // HD_COMM_ERROR while initialising
    let e = OpenHapticsMaster::open_named(OMNI, &fake.config()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::CommunicationLost, "{e}");
    assert!(!fake.scheduler_running());
    // The failure left nothing behind: the device opens now.
    let mut m = OpenHapticsMaster::open_named(OMNI, &fake.config()).unwrap();
    m.close().unwrap();
}

#[test]
fn a_configuration_with_an_improper_axis_map_is_refused() {
    let fake = Fake::new("badaxes");
    let cfg = OhConfig {
        axes: AxisMap([Axis::NegX, Axis::PosY, Axis::PosZ]),
        ..fake.config()
    };
    let e = OpenHapticsMaster::new(OMNI, &cfg).unwrap_err();
    assert!(matches!(e, OhError::Config(_)), "{e:?}");
}
