//! # The OpenHaptics backend: the real PHANToM Omni (master) and Premium 1.5A (slave)
//!
//! Both devices are served by the OpenHaptics **HD API**. This backend loads `libHD.so` at run
//! time ([`libloading`]), so Reprise builds and runs on machines without the SDK; choosing this
//! backend there fails with an [`ErrorKind::Unavailable`](crate::ErrorKind::Unavailable) error
//! that lists the paths tried and names the `REPRISE_HD_LIBRARY` variable. Operator's side
//! (install, device names, calibration, known problems): `docs/openhaptics.md`.
//!
//! ## For users
//! ```no_run
//! use reprise_hal::openhaptics::{OhConfig, OpenHapticsMaster, OpenHapticsSlave};
//! use reprise_hal::{Device, Master, Slave, SlaveCommand};
//! let config = OhConfig::default();
//! let mut master = OpenHapticsMaster::open_named("omni", &config)?;   // name from Touch Setup
//! let mut slave = OpenHapticsSlave::open_named("premium", &config)?;
//! master.calibrate()?; // stylus in the inkwell
//! slave.calibrate()?;
//! master.enable()?;
//! slave.enable()?;
//! let s = slave.read()?;
//! slave.command(&SlaveCommand::Idle)?;
//! # let _ = (s, master.read()?);
//! # Ok::<(), reprise_hal::openhaptics::OhError>(())
//! ```
//!
//! ## How it works
//! - **One scheduler** per process (`context.rs`): every device's callback runs in the HD
//!   scheduler thread at `HD_MAX_SCHEDULER_PRIORITY`. All HD calls after `open` happen in that
//!   thread: the application only posts requests (forces on/off, calibration) and commands.
//! - **Lock-free hand-off** ([`handoff`]): the callback publishes each state sample, and the
//!   application each command, through single-writer sequence locks of fixed-size words. The
//!   callback never blocks, locks or allocates.
//! - **Conversion in one place** ([`convert`]): device millimetres and axes to HAL metres and
//!   frames, HAL forces back to device axes.
//! - **Limits** ([`crate::thermal`], the HAL's one thermal model): forces are clamped to the peak
//!   the device reports (`HD_NOMINAL_MAX_FORCE`), ramping down to the continuous limit it reports
//!   (`HD_NOMINAL_MAX_CONTINUOUS_FORCE`) as the motors heat; the motors' own
//!   `HD_MOTOR_TEMPERATURE` is a floor under the model's heat, and the heat is carried from one
//!   open to the next. Workspace, stiffness, damping and DOF are read from the device
//!   (`HD_USABLE_WORKSPACE_DIMENSIONS`, `HD_NOMINAL_MAX_STIFFNESS`, `HD_NOMINAL_MAX_DAMPING`,
//!   `HD_INPUT_DOF`/`HD_OUTPUT_DOF`); a parameter an older device lacks is a warning in its
//!   [`DeviceReport`] and the published figure is used.
//! - **Bring-up** ([`probe`]): open a device without forces, watch its servo loop for a while and
//!   report what it is and how it runs (`reprise devices`).
//! - **The slave's impedance loop** `F = K (x_d − x) + D (v_d − v) + F_ff` is closed inside the
//!   callback, at the servo rate, with the state read in the same tick (`servo.rs`).
//! - **Faults**: every HD error the callback sees latches a fault ([`errors::kind_of`] maps each
//!   code to an [`ErrorKind`](crate::ErrorKind)) and cuts the motors; `read` and `command` then
//!   fail with it (so the runtime goes to Hold) and `status` is `Fault(kind)`. A callback whose
//!   heartbeat is older than [`OhConfig::watchdog_s`] is a `Timing` fault. `disable` clears a
//!   fault; a cause that persists trips again.
//!
//! ## For implementers
//! The real-time contract of the callback: bounded work, no allocation, no lock, no I/O; the
//! `unsafe` of the backend is confined to [`ffi`] (the library and its functions) and the
//! callback's entry point in `servo.rs`. Tests run against a stand-in HD library written in C
//! (`hal/tests/fake_hd/fake_hd.c`) that simulates a point mass in millimetres and injects errors.

mod context;
pub mod convert;
mod device;
pub mod errors;
pub mod ffi;
pub mod handoff;
pub mod probe;
mod servo;

pub use convert::{Axis, AxisMap};
pub use device::{DeviceReport, OhConfig, OpenHapticsMaster, OpenHapticsSlave};
pub use errors::OhError;
pub use ffi::LIBRARY_ENV;
pub use probe::{probe, Probe};
