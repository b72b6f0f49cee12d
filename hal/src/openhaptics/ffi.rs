//! The HD API of OpenHaptics, loaded at run time: the constants, the C types, and one safe wrapper
//! per function Reprise calls.
//!
//! Every value below is copied from the SensAble/3D Systems OpenHaptics 3.x headers:
//! `HD/hdDefines.h` (error codes, parameter names, capabilities, calibration styles, scheduler
//! priorities), `HD/hdDevice.h` (device function prototypes) and `HD/hdScheduler.h` (callback and
//! scheduler prototypes, `HD_CALLBACK_*`). The copies consulted are the ones in the public
//! repository `hhmai/PhantomAPI` (`include/HD/hdDefines.h`, `include/HD/hdDevice.h`, header
//! version 3.00.66) and the `hdScheduler.h` shipped with the same SDK.
//!
//! **Calling convention.** The headers declare every HD function `HDAPI ... HDAPIENTRY`, and
//! `HDAPIENTRY` / `HDCALLBACK` are `__stdcall` on Windows and empty elsewhere. The prototypes
//! below are therefore `extern "system"`, which is `__stdcall` on 32-bit Windows and the C
//! convention everywhere else (on x86-64, Windows included, the two are the same).
//!
//! **Loading.** A library is loaded once per file and never unloaded: the HD scheduler thread
//! and the threads the driver starts belong to it and may still run after the last device is
//! closed (a scheduler that was never stopped, a driver thread), and unmapping code a thread
//! still runs is a crash. The cost is one mapping per process.
//!
//! `unsafe` in this backend lives here and in the scheduler callback's entry point only: each
//! wrapper calls a function pointer resolved from the library with the prototype of the header,
//! passes only pointers to live buffers exactly as large as the HD API writes for that parameter
//! (`hdGetDoublev` is called only through a [`Doubles`] parameter that names its size), and can
//! only be called while the library is loaded, which is always once it has been (see above). The
//! function table (`HdApi`, private to the OpenHaptics module) keeps its pointers to itself.

use std::ffi::{c_char, c_int, c_uint, c_ulong, c_void, CStr, CString};
use std::path::{Path, PathBuf};

/// `HHD`: a device handle (`typedef unsigned int HHD`).
pub type Hhd = c_uint;
/// `HDenum` (`typedef unsigned int HDenum`).
pub type HdEnum = c_uint;
/// `HDerror` (`typedef unsigned int HDerror`).
pub type HdErrorCode = c_uint;
/// `HDCallbackCode` (`typedef unsigned int HDCallbackCode`).
pub type HdCallbackCode = c_uint;
/// `HDSchedulerHandle` (`typedef unsigned long HDSchedulerHandle`).
pub type HdSchedulerHandle = c_ulong;
/// `HDSchedulerCallback`: `HDCallbackCode (HDCALLBACK *)(void *pUserData)`; `HDCALLBACK` is
/// `__stdcall` on Windows and empty elsewhere, which `extern "system"` matches.
pub type HdSchedulerCallback = unsafe extern "system" fn(*mut c_void) -> HdCallbackCode;
/// `HDboolean` (`typedef unsigned char HDboolean`).
pub type HdBoolean = u8;

/// `HDErrorInfo`, returned by value from `hdGetError`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HdErrorInfo {
    /// The `HD_` error code.
    pub error_code: HdErrorCode,
    /// The original internal device-generated error.
    pub internal_error_code: c_int,
    /// The handle of the current device when the error occurred.
    pub hhd: Hhd,
}

// --- hdDefines.h: error codes -------------------------------------------------------------------
/// No error.
pub const HD_SUCCESS: HdErrorCode = 0x0000;
/// Function errors.
pub const HD_INVALID_ENUM: HdErrorCode = 0x0100;
#[allow(missing_docs)]
pub const HD_INVALID_VALUE: HdErrorCode = 0x0101;
#[allow(missing_docs)]
pub const HD_INVALID_OPERATION: HdErrorCode = 0x0102;
#[allow(missing_docs)]
pub const HD_INVALID_INPUT_TYPE: HdErrorCode = 0x0103;
#[allow(missing_docs)]
pub const HD_BAD_HANDLE: HdErrorCode = 0x0104;
/// Force errors.
pub const HD_WARM_MOTORS: HdErrorCode = 0x0200;
#[allow(missing_docs)]
pub const HD_EXCEEDED_MAX_FORCE: HdErrorCode = 0x0201;
#[allow(missing_docs)]
pub const HD_EXCEEDED_MAX_FORCE_IMPULSE: HdErrorCode = 0x0202;
#[allow(missing_docs)]
pub const HD_EXCEEDED_MAX_VELOCITY: HdErrorCode = 0x0203;
#[allow(missing_docs)]
pub const HD_FORCE_ERROR: HdErrorCode = 0x0204;
/// Device errors.
pub const HD_DEVICE_FAULT: HdErrorCode = 0x0300;
#[allow(missing_docs)]
pub const HD_DEVICE_ALREADY_INITIATED: HdErrorCode = 0x0301;
#[allow(missing_docs)]
pub const HD_COMM_ERROR: HdErrorCode = 0x0302;
#[allow(missing_docs)]
pub const HD_COMM_CONFIG_ERROR: HdErrorCode = 0x0303;
#[allow(missing_docs)]
pub const HD_TIMER_ERROR: HdErrorCode = 0x0304;
/// Haptic rendering context errors.
pub const HD_ILLEGAL_BEGIN: HdErrorCode = 0x0400;
#[allow(missing_docs)]
pub const HD_ILLEGAL_END: HdErrorCode = 0x0401;
#[allow(missing_docs)]
pub const HD_FRAME_ERROR: HdErrorCode = 0x0402;
/// Scheduler errors.
pub const HD_INVALID_PRIORITY: HdErrorCode = 0x0500;
#[allow(missing_docs)]
pub const HD_SCHEDULER_FULL: HdErrorCode = 0x0501;
/// Licensing errors.
pub const HD_INVALID_LICENSE: HdErrorCode = 0x0600;

// --- hdDefines.h: get/set parameters -----------------------------------------------------------
/// `HDint` bit mask of the pressed stylus buttons.
pub const HD_CURRENT_BUTTONS: HdEnum = 0x2000;
/// `HDboolean`: the inkwell switch. Public drivers read it with `hdGetBooleanv` and take 0 as
/// "stylus in the inkwell" (the switch is released when the stylus is out).
pub const HD_CURRENT_INKWELL_SWITCH: HdEnum = 0x2002;
/// 3 `HDdouble`: tip position, mm.
pub const HD_CURRENT_POSITION: HdEnum = 0x2050;
/// 3 `HDdouble`: tip velocity, mm/s.
pub const HD_CURRENT_VELOCITY: HdEnum = 0x2051;
/// 16 `HDdouble`: the end-effector transform, column-major 4 × 4, translation in mm.
pub const HD_CURRENT_TRANSFORM: HdEnum = 0x2052;
/// 3 `HDdouble`: the base joint angles, rad.
pub const HD_CURRENT_JOINT_ANGLES: HdEnum = 0x2100;
/// String: the device model.
pub const HD_DEVICE_MODEL_TYPE: HdEnum = 0x2501;
/// String: the serial number.
pub const HD_DEVICE_SERIAL_NUMBER: HdEnum = 0x2504;
/// 6 `HDdouble`: the usable workspace box, `minX, minY, minZ, maxX, maxY, maxZ`, mm.
pub const HD_USABLE_WORKSPACE_DIMENSIONS: HdEnum = 0x2551;
/// `HDint`: degrees of freedom sensed (3 or 6).
pub const HD_INPUT_DOF: HdEnum = 0x2553;
/// `HDint`: degrees of freedom actuated (3 or 6); also the number of motors.
pub const HD_OUTPUT_DOF: HdEnum = 0x2554;
/// `HDint` bit mask of the calibration styles the device supports.
pub const HD_CALIBRATION_STYLE: HdEnum = 0x2555;
/// `HDint`: the servo rate, Hz.
pub const HD_UPDATE_RATE: HdEnum = 0x2600;
/// `HDdouble`: the highest stiffness the device renders stably, N/mm.
pub const HD_NOMINAL_MAX_STIFFNESS: HdEnum = 0x2602;
/// `HDdouble`: the highest damping the device renders stably, N·s/mm.
pub const HD_NOMINAL_MAX_DAMPING: HdEnum = 0x2609;
/// `HDdouble` per motor (`HD_OUTPUT_DOF` of them): the motors' modelled temperature, normalised so
/// that 0 is ambient and 1 is where the device cuts its forces with `HD_WARM_MOTORS`.
pub const HD_MOTOR_TEMPERATURE: HdEnum = 0x2605;
/// `HDdouble`: nominal peak force, N.
pub const HD_NOMINAL_MAX_FORCE: HdEnum = 0x2603;
/// `HDdouble`: nominal continuous force, N.
pub const HD_NOMINAL_MAX_CONTINUOUS_FORCE: HdEnum = 0x2604;
/// 3 `HDdouble`: the force to render, N, device axes.
pub const HD_CURRENT_FORCE: HdEnum = 0x2700;

// --- hdDefines.h: capabilities, priorities, calibration ----------------------------------------
/// Capability: motors on.
pub const HD_FORCE_OUTPUT: HdEnum = 0x4000;
/// `HD_MAX_SCHEDULER_PRIORITY` is `USHRT_MAX`.
pub const HD_MAX_SCHEDULER_PRIORITY: u16 = u16::MAX;
/// `hdCheckCalibration`: calibrated.
pub const HD_CALIBRATION_OK: HdEnum = 0x5000;
/// `hdCheckCalibration`: `hdUpdateCalibration` will fix it.
pub const HD_CALIBRATION_NEEDS_UPDATE: HdEnum = 0x5001;
/// `hdCheckCalibration`: the operator must act (inkwell, reset position).
pub const HD_CALIBRATION_NEEDS_MANUAL_INPUT: HdEnum = 0x5002;
/// Calibration style: hold the arm at its reset position, then reset the encoders (Premium).
pub const HD_CALIBRATION_ENCODER_RESET: HdEnum = 1 << 0;
/// Calibration style: the device calibrates itself as it moves.
pub const HD_CALIBRATION_AUTO: HdEnum = 1 << 1;
/// Calibration style: put the stylus in the inkwell (Omni).
pub const HD_CALIBRATION_INKWELL: HdEnum = 1 << 2;
/// `HD_DEVICE_BUTTON_1`, `HD_DEVICE_BUTTON_2`.
pub const HD_DEVICE_BUTTON_1: c_int = 1 << 0;
#[allow(missing_docs)]
pub const HD_DEVICE_BUTTON_2: c_int = 1 << 1;
/// The null device handle.
pub const HD_INVALID_HANDLE: Hhd = 0xFFFF_FFFF;

// --- hdScheduler.h -------------------------------------------------------------------------------
/// Callback return: finished, unschedule me.
pub const HD_CALLBACK_DONE: HdCallbackCode = 0;
/// Callback return: run me again next tick.
pub const HD_CALLBACK_CONTINUE: HdCallbackCode = 1;

/// The name of the environment variable that points at the HD library.
pub const LIBRARY_ENV: &str = "REPRISE_HD_LIBRARY";

/// Where the HD library is looked for when neither the configuration nor [`LIBRARY_ENV`] names
/// it: the loader's search path first, then the places the OpenHaptics for Linux installers use.
///
/// The OpenHaptics 3.0 installer for the legacy PHANToM Device Drivers (FireWire Omni, Premium)
/// installs `libHD.so.3.0.0`, the 3.4 installer for the Touch driver `libHD.so.3.4.0`; both expect
/// the `libHD.so` symlink an install step makes (docs/openhaptics.md). On Windows the library is
/// `hd.dll`, found through `PATH` (the installer's `OH_SDK_BASE\bin`).
#[cfg(not(windows))]
pub const DEFAULT_LIBRARY_CANDIDATES: &[&str] = &[
    "libHD.so",
    "libHD.so.3.4.0",
    "libHD.so.3.0.0",
    "libHD.so.3.4",
    "libHD.so.3.0",
    "libHD.so.3",
    "/usr/lib/libHD.so",
    "/usr/lib/libHD.so.3.4.0",
    "/usr/lib/libHD.so.3.0.0",
    "/usr/lib64/libHD.so",
    "/usr/lib64/libHD.so.3.0.0",
    "/usr/lib/x86_64-linux-gnu/libHD.so",
    "/usr/local/lib/libHD.so",
    "/opt/OpenHaptics/Developer/lib/libHD.so",
    "/opt/OpenHaptics/Developer/3.0/lib/libHD.so.3.0.0",
];
/// See the non-Windows list.
#[cfg(windows)]
pub const DEFAULT_LIBRARY_CANDIDATES: &[&str] = &["hd.dll", "HD.dll"];

type FnInitDevice = unsafe extern "system" fn(*const c_char) -> Hhd;
type FnHandle = unsafe extern "system" fn(Hhd);
type FnGetDoublev = unsafe extern "system" fn(HdEnum, *mut f64);
type FnGetIntegerv = unsafe extern "system" fn(HdEnum, *mut c_int);
type FnGetBooleanv = unsafe extern "system" fn(HdEnum, *mut HdBoolean);
type FnGetString = unsafe extern "system" fn(HdEnum) -> *const c_char;
type FnSetDoublev = unsafe extern "system" fn(HdEnum, *const f64);
type FnEnum = unsafe extern "system" fn(HdEnum);
type FnGetError = unsafe extern "system" fn() -> HdErrorInfo;
type FnCheckCalibration = unsafe extern "system" fn() -> HdEnum;
type FnVoid = unsafe extern "system" fn();
type FnScheduleAsync =
    unsafe extern "system" fn(HdSchedulerCallback, *mut c_void, u16) -> HdSchedulerHandle;
type FnUnschedule = unsafe extern "system" fn(HdSchedulerHandle);

/// The function pointers, valid while the library they came from is loaded (see [`HdApi`]).
#[derive(Debug, Clone, Copy)]
struct HdFns {
    init_device: FnInitDevice,
    make_current_device: FnHandle,
    disable_device: FnHandle,
    begin_frame: FnHandle,
    end_frame: FnHandle,
    get_doublev: FnGetDoublev,
    get_integerv: FnGetIntegerv,
    get_booleanv: FnGetBooleanv,
    get_string: FnGetString,
    set_doublev: FnSetDoublev,
    enable: FnEnum,
    disable: FnEnum,
    get_error: FnGetError,
    check_calibration: FnCheckCalibration,
    update_calibration: FnEnum,
    start_scheduler: FnVoid,
    stop_scheduler: FnVoid,
    schedule_asynchronous: FnScheduleAsync,
    unschedule: FnUnschedule,
}

/// The HD functions Reprise uses, resolved from one loaded library, which is never unloaded (see
/// the module docs), so a call through the table always reaches loaded code.
#[derive(Debug, Clone)]
pub(super) struct HdApi {
    fns: HdFns,
    _lib: &'static libloading::Library,
}

/// A `hdGetDoublev` parameter and the most doubles the HD API writes for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Doubles<const N: usize>(HdEnum);

impl<const N: usize> Doubles<N> {
    /// The parameter's `HD_` name.
    pub fn name(self) -> HdEnum {
        self.0
    }
}

/// `HD_CURRENT_POSITION`: 3 doubles, mm.
pub const CURRENT_POSITION: Doubles<3> = Doubles(HD_CURRENT_POSITION);
/// `HD_CURRENT_VELOCITY`: 3 doubles, mm/s.
pub const CURRENT_VELOCITY: Doubles<3> = Doubles(HD_CURRENT_VELOCITY);
/// `HD_CURRENT_TRANSFORM`: 16 doubles, column-major 4 × 4.
pub const CURRENT_TRANSFORM: Doubles<16> = Doubles(HD_CURRENT_TRANSFORM);
/// `HD_CURRENT_JOINT_ANGLES`: 3 doubles, rad.
pub const CURRENT_JOINT_ANGLES: Doubles<3> = Doubles(HD_CURRENT_JOINT_ANGLES);
/// `HD_NOMINAL_MAX_FORCE`: 1 double, N.
pub const NOMINAL_MAX_FORCE: Doubles<1> = Doubles(HD_NOMINAL_MAX_FORCE);
/// `HD_NOMINAL_MAX_CONTINUOUS_FORCE`: 1 double, N.
pub const NOMINAL_MAX_CONTINUOUS_FORCE: Doubles<1> = Doubles(HD_NOMINAL_MAX_CONTINUOUS_FORCE);
/// `HD_USABLE_WORKSPACE_DIMENSIONS`: 6 doubles, mm.
pub const USABLE_WORKSPACE_DIMENSIONS: Doubles<6> = Doubles(HD_USABLE_WORKSPACE_DIMENSIONS);
/// `HD_NOMINAL_MAX_STIFFNESS`: 1 double, N/mm.
pub const NOMINAL_MAX_STIFFNESS: Doubles<1> = Doubles(HD_NOMINAL_MAX_STIFFNESS);
/// `HD_NOMINAL_MAX_DAMPING`: 1 double, N·s/mm.
pub const NOMINAL_MAX_DAMPING: Doubles<1> = Doubles(HD_NOMINAL_MAX_DAMPING);
/// `HD_MOTOR_TEMPERATURE`: one double per motor, `HD_OUTPUT_DOF` ≤ 6 of them.
pub const MOTOR_TEMPERATURE: Doubles<6> = Doubles(HD_MOTOR_TEMPERATURE);

/// Why the library could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum LoadFailure {
    /// No candidate could be loaded: each path tried with the loader's reason.
    NotFound(Vec<(String, String)>),
    /// The library loaded but lacks a function.
    MissingSymbol {
        /// The library.
        library: String,
        /// The function.
        symbol: &'static str,
        /// The loader's words.
        reason: String,
    },
}

/// A loaded HD library and its functions. The library is unloaded when this and every clone
/// of its function table are gone.
#[derive(Debug)]
pub(super) struct Loaded {
    /// The functions.
    pub(super) api: HdApi,
    /// The file that was loaded.
    pub(super) path: PathBuf,
}

/// The paths to try, in order: the configured one, else the environment variable, else the
/// defaults.
pub(super) fn candidates(configured: Option<&Path>, env: Option<&str>) -> Vec<PathBuf> {
    if let Some(p) = configured {
        return vec![p.to_path_buf()];
    }
    if let Some(e) = env.filter(|e| !e.is_empty()) {
        return vec![PathBuf::from(e)];
    }
    DEFAULT_LIBRARY_CANDIDATES
        .iter()
        .map(PathBuf::from)
        .collect()
}

impl Loaded {
    /// Load the first candidate that loads and bind every function.
    pub(super) fn load(candidates: &[PathBuf]) -> Result<Self, LoadFailure> {
        let mut tried = Vec::new();
        for path in candidates {
            // SAFETY: loading a shared library runs its initialisers. The candidates are the HD
            // library named by the operator (configuration or REPRISE_HD_LIBRARY) or installed by
            // the OpenHaptics SDK in the standard places; its initialisers are the SDK's.
            match unsafe { libloading::Library::new(path) } {
                Ok(lib) => {
                    let fns = HdFns::bind(&lib).map_err(|(symbol, reason)| {
                        LoadFailure::MissingSymbol {
                            library: path.display().to_string(),
                            symbol,
                            reason,
                        }
                    })?;
                    // Never unloaded (module docs): its threads may outlive every device.
                    let lib: &'static libloading::Library = Box::leak(Box::new(lib));
                    return Ok(Self {
                        api: HdApi { fns, _lib: lib },
                        path: path.clone(),
                    });
                }
                Err(e) => tried.push((path.display().to_string(), e.to_string())),
            }
        }
        Err(LoadFailure::NotFound(tried))
    }
}

macro_rules! bind {
    ($lib:expr, $name:literal) => {{
        // SAFETY: the symbol is declared in hdDevice.h / hdScheduler.h with exactly the
        // prototype of the field's function-pointer type (see the `Fn*` aliases above); the
        // library it comes from is never unloaded (module docs).
        match unsafe { $lib.get(concat!($name, "\0").as_bytes()) } {
            Ok(sym) => *sym,
            Err(e) => return Err(($name, e.to_string())),
        }
    }};
}

impl HdFns {
    fn bind(lib: &libloading::Library) -> Result<Self, (&'static str, String)> {
        Ok(Self {
            init_device: bind!(lib, "hdInitDevice"),
            make_current_device: bind!(lib, "hdMakeCurrentDevice"),
            disable_device: bind!(lib, "hdDisableDevice"),
            begin_frame: bind!(lib, "hdBeginFrame"),
            end_frame: bind!(lib, "hdEndFrame"),
            get_doublev: bind!(lib, "hdGetDoublev"),
            get_integerv: bind!(lib, "hdGetIntegerv"),
            get_booleanv: bind!(lib, "hdGetBooleanv"),
            get_string: bind!(lib, "hdGetString"),
            set_doublev: bind!(lib, "hdSetDoublev"),
            enable: bind!(lib, "hdEnable"),
            disable: bind!(lib, "hdDisable"),
            get_error: bind!(lib, "hdGetError"),
            check_calibration: bind!(lib, "hdCheckCalibration"),
            update_calibration: bind!(lib, "hdUpdateCalibration"),
            start_scheduler: bind!(lib, "hdStartScheduler"),
            stop_scheduler: bind!(lib, "hdStopScheduler"),
            schedule_asynchronous: bind!(lib, "hdScheduleAsynchronous"),
            unschedule: bind!(lib, "hdUnschedule"),
        })
    }
}

impl HdApi {
    /// `hdInitDevice(name)`; an empty name opens the default device (`HD_DEFAULT_DEVICE`). Returns
    /// `HD_INVALID_HANDLE` on failure (then see [`HdApi::get_error`]).
    pub(super) fn init_device(&self, name: &str) -> Hhd {
        if name.is_empty() {
            // SAFETY: `HD_DEFAULT_DEVICE` is NULL and hdInitDevice accepts it (hdDefines.h).
            return unsafe { (self.fns.init_device)(std::ptr::null()) };
        }
        let Ok(c) = CString::new(name) else {
            return HD_INVALID_HANDLE;
        };
        // SAFETY: `c` is a NUL-terminated string alive for the call; HD copies what it keeps.
        unsafe { (self.fns.init_device)(c.as_ptr()) }
    }

    /// `hdMakeCurrentDevice(h)`.
    pub(super) fn make_current_device(&self, h: Hhd) {
        // SAFETY: plain value argument; an invalid handle is reported through hdGetError.
        unsafe { (self.fns.make_current_device)(h) }
    }

    /// `hdDisableDevice(h)`.
    pub(super) fn disable_device(&self, h: Hhd) {
        // SAFETY: plain value argument.
        unsafe { (self.fns.disable_device)(h) }
    }

    /// `hdBeginFrame(h)`.
    pub(super) fn begin_frame(&self, h: Hhd) {
        // SAFETY: plain value argument.
        unsafe { (self.fns.begin_frame)(h) }
    }

    /// `hdEndFrame(h)`.
    pub(super) fn end_frame(&self, h: Hhd) {
        // SAFETY: plain value argument.
        unsafe { (self.fns.end_frame)(h) }
    }

    /// `hdGetDoublev(param, buf)`: the (at most) `N` doubles the HD API writes for `param`; the
    /// ones it does not write stay 0.
    pub(super) fn get_doubles<const N: usize>(&self, param: Doubles<N>) -> [f64; N] {
        let mut buf = [0.0f64; N];
        // SAFETY: `Doubles<N>` exists only for parameters of which the HD API writes at most `N`
        // doubles (hdDefines.h; the constants above), and `buf` holds `N`, alive for the call.
        unsafe { (self.fns.get_doublev)(param.0, buf.as_mut_ptr()) };
        buf
    }

    /// `hdGetIntegerv(pname, buf)` for a parameter of at most 16 values; returns the first.
    pub(super) fn get_integer(&self, pname: HdEnum) -> c_int {
        let mut buf: [c_int; 16] = [0; 16];
        // SAFETY: `buf` holds 16 ints, more than any integer parameter read here (one each).
        unsafe { (self.fns.get_integerv)(pname, buf.as_mut_ptr()) };
        buf[0]
    }

    /// `hdGetBooleanv(pname, buf)` for a boolean parameter (`HDboolean`, one byte each; reading
    /// one with `hdGetIntegerv` may raise `HD_INVALID_INPUT_TYPE`); returns the first.
    pub(super) fn get_boolean(&self, pname: HdEnum) -> bool {
        let mut buf: [HdBoolean; 16] = [0; 16];
        // SAFETY: `buf` holds 16 bytes, more than any boolean parameter read here (one each).
        unsafe { (self.fns.get_booleanv)(pname, buf.as_mut_ptr()) };
        buf[0] != 0
    }

    /// `hdGetString(pname)`, copied; empty when HD returns NULL.
    pub(super) fn get_string(&self, pname: HdEnum) -> String {
        // SAFETY: value argument; HD returns NULL or a NUL-terminated string it owns.
        let p = unsafe { (self.fns.get_string)(pname) };
        if p.is_null() {
            return String::new();
        }
        // SAFETY: non-NULL, NUL-terminated, owned by HD and valid until the next HD call on this
        // thread; copied out at once.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }

    /// `hdSetDoublev(HD_CURRENT_FORCE, f)`.
    pub(super) fn set_force(&self, f: &[f64; 3]) {
        // SAFETY: HD_CURRENT_FORCE reads 3 doubles; `f` holds 3 and lives for the call.
        unsafe { (self.fns.set_doublev)(HD_CURRENT_FORCE, f.as_ptr()) }
    }

    /// `hdEnable(cap)`.
    pub(super) fn enable(&self, cap: HdEnum) {
        // SAFETY: plain value argument.
        unsafe { (self.fns.enable)(cap) }
    }

    /// `hdDisable(cap)`.
    pub(super) fn disable(&self, cap: HdEnum) {
        // SAFETY: plain value argument.
        unsafe { (self.fns.disable)(cap) }
    }

    /// `hdGetError()`: the most recent error on the stack, or `HD_SUCCESS`.
    pub(super) fn get_error(&self) -> HdErrorInfo {
        // SAFETY: no arguments; the struct is returned by value with the C layout of HDErrorInfo.
        unsafe { (self.fns.get_error)() }
    }

    /// Pop every error on the stack (at most 16); the first one that is not `HD_SUCCESS`.
    pub(super) fn drain_errors(&self) -> Option<HdErrorInfo> {
        let mut first = None;
        for _ in 0..16 {
            let e = self.get_error();
            if e.error_code == HD_SUCCESS {
                break;
            }
            first.get_or_insert(e);
        }
        first
    }

    /// `hdCheckCalibration()`.
    pub(super) fn check_calibration(&self) -> HdEnum {
        // SAFETY: no arguments.
        unsafe { (self.fns.check_calibration)() }
    }

    /// `hdUpdateCalibration(style)`.
    pub(super) fn update_calibration(&self, style: HdEnum) {
        // SAFETY: plain value argument.
        unsafe { (self.fns.update_calibration)(style) }
    }

    /// `hdStartScheduler()`.
    pub(super) fn start_scheduler(&self) {
        // SAFETY: no arguments.
        unsafe { (self.fns.start_scheduler)() }
    }

    /// `hdStopScheduler()`: returns once the scheduler thread no longer runs callbacks.
    pub(super) fn stop_scheduler(&self) {
        // SAFETY: no arguments.
        unsafe { (self.fns.stop_scheduler)() }
    }

    /// `hdScheduleAsynchronous(cb, user, HD_MAX_SCHEDULER_PRIORITY)`.
    ///
    /// # Safety
    /// `user` must stay valid for `cb` until the callback is known not to run any more (it
    /// returned `HD_CALLBACK_DONE`, was unscheduled while the scheduler was stopped, or the
    /// scheduler was stopped).
    pub(super) unsafe fn schedule_asynchronous(
        &self,
        cb: HdSchedulerCallback,
        user: *mut c_void,
    ) -> HdSchedulerHandle {
        // SAFETY: the caller keeps `user` alive as required above; `cb` has the HD callback ABI.
        unsafe { (self.fns.schedule_asynchronous)(cb, user, HD_MAX_SCHEDULER_PRIORITY) }
    }

    /// `hdUnschedule(handle)`.
    pub(super) fn unschedule(&self, handle: HdSchedulerHandle) {
        // SAFETY: plain value argument; an unknown handle is reported through hdGetError.
        unsafe { (self.fns.unschedule)(handle) }
    }
}
