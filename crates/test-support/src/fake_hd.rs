//! The stand-in HD library (`hal/tests/fake_hd/fake_hd.c`): built once per test binary with the
//! system C compiler (`$CC`, else `cc`), copied per test so that each test has its own library
//! (and scheduler thread), and driven through its `fakehd_*` control functions.
//!
//! ```no_run
//! let dir = std::env::temp_dir();
//! let fake = reprise_test_support::fake_hd::Fake::new(&dir, "example");
//! fake.set_buttons("omni", 0, 1); // stylus in the inkwell
//! let library = fake.path(); // `library_path` of the device's configuration
//! # let _ = library;
//! ```

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::ffi::{c_char, c_double, c_int, c_long, c_uint, CString};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The stand-in master's name.
pub const OMNI: &str = "omni";
/// The stand-in slave's name.
pub const PREMIUM: &str = "premium";
/// `HD_CALIBRATION_ENCODER_RESET`.
pub const HD_CALIBRATION_ENCODER_RESET: c_int = 1;
/// `HD_CALIBRATION_INKWELL`.
pub const HD_CALIBRATION_INKWELL: c_int = 4;
/// `HD_CALIBRATION_OK`.
pub const HD_CALIBRATION_OK: c_uint = 0x5000;
/// `HD_CALIBRATION_NEEDS_MANUAL_INPUT`.
pub const HD_CALIBRATION_NEEDS_MANUAL_INPUT: c_uint = 0x5002;

/// The C source of the stand-in.
pub fn source() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../hal/tests/fake_hd/fake_hd.c")
}

/// The platform's file name of the shared library `stem` (`libstem.so`, `stem.dll`, ...).
fn library_file_name(stem: &str) -> String {
    use std::env::consts::{DLL_PREFIX, DLL_SUFFIX};
    format!("{DLL_PREFIX}{stem}{DLL_SUFFIX}")
}

/// Compile the stand-in once per process into `dir`; the path of the built library.
pub fn built(dir: &Path) -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| {
        let src = source();
        let dir = dir.join(format!("fake_hd-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // `libfakehd.so` on Linux, `fakehd.dll` on Windows.
        let out = dir.join(library_file_name("fakehd"));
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

/// One test's private copy of the stand-in, with its control functions. It holds the two
/// standard devices: [`OMNI`] (PHANTOM Omni, 3.3 N / 0.88 N, inkwell calibration, 50 g) and
/// [`PREMIUM`] (PHANTOM Premium 1.5, 8.5 N / 1.4 N, encoder reset, 100 g).
pub struct Fake {
    path: PathBuf,
    lib: libloading::Library,
}

impl Fake {
    /// A fresh copy named after `test`, built under `dir` (the test's `CARGO_TARGET_TMPDIR`).
    pub fn new(dir: &Path, test: &str) -> Self {
        let path = built(dir).with_file_name(library_file_name(&format!("fakehd-{test}")));
        std::fs::copy(built(dir), &path).unwrap();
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

    /// The library file (a device configuration's `library_path`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn sym<T: Copy>(&self, name: &str) -> T {
        // SAFETY: every caller names a fakehd_* function with the C prototype given as `T`
        // (see fake_hd.c); the library outlives the call since `self` owns it.
        unsafe { *self.lib.get::<T>(name.as_bytes()).unwrap() }
    }

    fn with_name<R>(&self, name: &str, f: impl FnOnce(*const c_char) -> R) -> R {
        let n = CString::new(name).unwrap();
        f(n.as_ptr())
    }

    /// Add a device.
    pub fn add(&self, name: &str, model: &str, max: f64, cont: f64, styles: c_int, mass: f64) {
        let f: unsafe extern "C" fn(
            *const c_char,
            *const c_char,
            c_double,
            c_double,
            c_int,
            c_double,
        ) = self.sym("fakehd_add_device");
        let m = CString::new(model).unwrap();
        // SAFETY: NUL-terminated strings alive for the call; the fake copies them.
        self.with_name(name, |n| unsafe {
            f(n, m.as_ptr(), max, cont, styles, mass)
        })
    }

    /// Put a device at `pos_mm` moving at `vel_mm_s`; `hold` pins it there.
    pub fn set_state(&self, name: &str, pos_mm: [f64; 3], vel_mm_s: [f64; 3], hold: bool) {
        let f: unsafe extern "C" fn(*const c_char, *const c_double, *const c_double, c_int) =
            self.sym("fakehd_set_state");
        // SAFETY: both arrays hold the 3 doubles the fake reads.
        self.with_name(name, |n| unsafe {
            f(n, pos_mm.as_ptr(), vel_mm_s.as_ptr(), c_int::from(hold))
        })
    }

    /// The force the device renders now, device axes, N.
    pub fn force(&self, name: &str) -> [f64; 3] {
        let f: unsafe extern "C" fn(*const c_char, *mut c_double) = self.sym("fakehd_get_force");
        let mut out = [0.0; 3];
        // SAFETY: `out` holds the 3 doubles the fake writes.
        self.with_name(name, |n| unsafe { f(n, out.as_mut_ptr()) });
        out
    }

    /// A `fakehd_*(name) -> int` query.
    pub fn int_of(&self, func: &str, name: &str) -> c_int {
        let f: unsafe extern "C" fn(*const c_char) -> c_int = self.sym(func);
        // SAFETY: a NUL-terminated string alive for the call.
        self.with_name(name, |n| unsafe { f(n) })
    }

    /// Whether the device's motors are on.
    pub fn motors_on(&self, name: &str) -> bool {
        self.int_of("fakehd_force_enabled", name) == 1
    }

    /// Press `buttons` (bit mask) and put the stylus in (`inkwell = 1`) or out of the inkwell.
    pub fn set_buttons(&self, name: &str, buttons: c_int, inkwell: c_int) {
        let f: unsafe extern "C" fn(*const c_char, c_int, c_int) = self.sym("fakehd_set_buttons");
        // SAFETY: a NUL-terminated string alive for the call.
        self.with_name(name, |n| unsafe { f(n, buttons, inkwell) })
    }

    /// Set what `hdCheckCalibration` reports.
    pub fn set_calibration(&self, name: &str, status: c_uint) {
        let f: unsafe extern "C" fn(*const c_char, c_uint) = self.sym("fakehd_set_calibration");
        // SAFETY: a NUL-terminated string alive for the call.
        self.with_name(name, |n| unsafe { f(n, status) })
    }

    /// Make the identification parameter `pname` unsupported on the device.
    pub fn set_missing(&self, name: &str, pname: c_uint) {
        let f: unsafe extern "C" fn(*const c_char, c_uint) = self.sym("fakehd_set_missing");
        // SAFETY: a NUL-terminated string alive for the call.
        self.with_name(name, |n| unsafe { f(n, pname) })
    }

    /// Set every motor's reported temperature (0 ambient, 1 overheated).
    pub fn set_motor_temperature(&self, name: &str, t: f64) {
        let f: unsafe extern "C" fn(*const c_char, c_double) =
            self.sym("fakehd_set_motor_temperature");
        // SAFETY: a NUL-terminated string alive for the call.
        self.with_name(name, |n| unsafe { f(n, t) })
    }

    /// Set the usable workspace, `minX, minY, minZ, maxX, maxY, maxZ`, mm.
    pub fn set_workspace(&self, name: &str, ws_mm: [f64; 6]) {
        let f: unsafe extern "C" fn(*const c_char, *const c_double) =
            self.sym("fakehd_set_workspace");
        // SAFETY: the array holds the 6 doubles the fake reads.
        self.with_name(name, |n| unsafe { f(n, ws_mm.as_ptr()) })
    }

    /// Set the nominal stiffness (N/mm) and damping (N·s/mm) and the input and output DOF.
    pub fn set_limits(&self, name: &str, k: f64, d: f64, input_dof: c_int, output_dof: c_int) {
        let f: unsafe extern "C" fn(*const c_char, c_double, c_double, c_int, c_int) =
            self.sym("fakehd_set_limits");
        // SAFETY: a NUL-terminated string alive for the call.
        self.with_name(name, |n| unsafe { f(n, k, d, input_dof, output_dof) })
    }

    /// A `fakehd_*(unsigned)` control.
    pub fn call_u(&self, func: &str, v: c_uint) {
        let f: unsafe extern "C" fn(c_uint) = self.sym(func);
        // SAFETY: plain value argument.
        unsafe { f(v) }
    }

    /// Raise `code` at the end of the next frame.
    pub fn inject_error(&self, code: c_uint) {
        self.call_u("fakehd_inject_error", code);
    }

    /// Stall the next scheduler tick for `ms`.
    pub fn stall(&self, ms: c_int) {
        let f: unsafe extern "C" fn(c_int) = self.sym("fakehd_stall_callback");
        // SAFETY: plain value argument.
        unsafe { f(ms) }
    }

    /// A `fakehd_*() -> long` query.
    pub fn global(&self, func: &str) -> c_long {
        let f: unsafe extern "C" fn() -> c_long = self.sym(func);
        // SAFETY: no arguments.
        unsafe { f() }
    }

    /// Whether the fake scheduler runs.
    pub fn scheduler_running(&self) -> bool {
        let f: unsafe extern "C" fn() -> c_int = self.sym("fakehd_scheduler_running");
        // SAFETY: no arguments.
        unsafe { f() == 1 }
    }

    /// How many callbacks are scheduled.
    pub fn callbacks(&self) -> c_int {
        let f: unsafe extern "C" fn() -> c_int = self.sym("fakehd_callback_count");
        // SAFETY: no arguments.
        unsafe { f() }
    }
}
