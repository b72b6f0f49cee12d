//! One loaded HD library per process and file, and its scheduler.
//!
//! The HD scheduler is process-wide: one thread runs the callbacks of every device. OpenHaptics
//! wants every device initialised before the scheduler starts, so opening or closing a device
//! while others run **pauses** the scheduler: every callback is unscheduled, the scheduler
//! stopped, the device initialised or disabled, then the callbacks scheduled again and the
//! scheduler restarted. During the pause the other devices' watchdogs are told to wait
//! (their `grace_until_ns`), so a pause is not mistaken for a stall. (Open the master and the
//! slave before moving them: a pause lasts a few servo periods.)
//!
//! Lifetime rule that keeps the callback's raw pointer valid: a [`Servo`] stays in the registry,
//! owned by an `Arc`, until the scheduler has been stopped after its callback was unscheduled —
//! `hdStopScheduler` returns only once the scheduler thread runs no callback — and the library
//! itself is unloaded only when the last device has gone and the scheduler is stopped.

use super::errors::OhError;
use super::ffi::{candidates, HdApi, Hhd, LoadFailure, Loaded, HD_SUCCESS, LIBRARY_ENV};
use super::servo::{servo_callback, Servo};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, Weak};
use std::time::{Duration, Instant};

/// The loaded libraries, by canonical path.
static REGISTRY: Mutex<Vec<(PathBuf, Weak<HdContext>)>> = Mutex::new(Vec::new());

/// A loaded HD library and the devices its scheduler serves.
#[derive(Debug)]
pub(crate) struct HdContext {
    loaded: Loaded,
    sched: Mutex<Sched>,
}

#[derive(Debug, Default)]
struct Sched {
    running: bool,
    next_id: u64,
    entries: Vec<Entry>,
}

#[derive(Debug)]
struct Entry {
    id: u64,
    servo: Arc<Servo>,
    handle: Option<super::ffi::HdSchedulerHandle>,
}

fn canonical(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The context of the HD library named by `configured`, else by `REPRISE_HD_LIBRARY`, else found
/// in the default places; loaded on first use and shared by every device opened through it.
pub(crate) fn context(configured: Option<&Path>) -> Result<Arc<HdContext>, OhError> {
    let env = std::env::var(LIBRARY_ENV).ok();
    let cands = candidates(configured, env.as_deref());
    let mut reg = lock(&REGISTRY);
    reg.retain(|(_, w)| w.strong_count() > 0);
    for c in &cands {
        let key = canonical(c);
        if let Some(ctx) = reg
            .iter()
            .find(|(p, _)| *p == key)
            .and_then(|(_, w)| w.upgrade())
        {
            return Ok(ctx);
        }
    }
    let loaded = Loaded::load(&cands).map_err(|f| match f {
        LoadFailure::NotFound(tried) => OhError::LibraryNotFound {
            tried: tried
                .iter()
                .map(|(p, why)| format!("{p} ({why})"))
                .collect::<Vec<_>>()
                .join("; "),
            env: LIBRARY_ENV,
        },
        LoadFailure::MissingSymbol {
            library,
            symbol,
            reason,
        } => OhError::MissingSymbol {
            library,
            symbol,
            reason,
        },
    })?;
    let key = canonical(&loaded.path);
    let ctx = Arc::new(HdContext {
        loaded,
        sched: Mutex::new(Sched::default()),
    });
    reg.push((key, Arc::downgrade(&ctx)));
    Ok(ctx)
}

/// What opening a device produced, for the caller to build its servo from.
pub(crate) struct Opened<T> {
    pub id: u64,
    pub servo: Arc<Servo>,
    pub extra: T,
}

impl HdContext {
    /// The library's functions.
    pub(super) fn api(&self) -> &HdApi {
        &self.loaded.api
    }

    /// The file the library was loaded from.
    pub(crate) fn path(&self) -> &Path {
        &self.loaded.path
    }

    /// Initialise a device with the scheduler paused, build its servo, schedule its callback and
    /// (re)start the scheduler; waits up to `first_tick` for the callback's first run.
    pub(super) fn add_device<T>(
        &self,
        device: &str,
        init: impl FnOnce(&HdApi) -> Result<(Hhd, T), OhError>,
        make_servo: impl FnOnce(Hhd, &T) -> Servo,
        first_tick: Duration,
    ) -> Result<Opened<T>, OhError> {
        let api = self.api();
        let mut s = lock(&self.sched);
        self.pause(&mut s);
        let (h, extra) = match init(api) {
            Ok(v) => v,
            Err(e) => {
                self.resume(&mut s);
                return Err(e);
            }
        };
        let servo = Arc::new(make_servo(h, &extra));
        let id = s.next_id;
        s.next_id += 1;
        s.entries.push(Entry {
            id,
            servo: servo.clone(),
            handle: None,
        });
        if let Err(e) = self.resume_checked(&mut s, device) {
            // Take the new device out again; the others keep running.
            self.pause(&mut s);
            s.entries.retain(|en| en.id != id);
            api.disable_device(h);
            let _ = api.drain_errors();
            self.resume(&mut s);
            return Err(e);
        }
        drop(s);
        let deadline = Instant::now() + first_tick;
        while servo.ticks.load(Ordering::Acquire) == 0 {
            if Instant::now() > deadline {
                self.remove_device(id, h, Duration::ZERO);
                return Err(OhError::Fault {
                    kind: crate::ErrorKind::Timing,
                    code: HD_SUCCESS,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(Opened { id, servo, extra })
    }

    /// Stop device `id` (handle `h`): ask its callback to zero the force and finish (waiting up
    /// to `wait`), take it out of the scheduler, disable the device, and restart the scheduler
    /// for the others (or leave it stopped when none is left).
    pub(crate) fn remove_device(&self, id: u64, h: Hhd, wait: Duration) {
        let api = self.api();
        let mut s = lock(&self.sched);
        if let Some(en) = s.entries.iter().find(|en| en.id == id) {
            let servo = en.servo.clone();
            servo.stop.store(true, Ordering::Release);
            if s.running {
                let deadline = Instant::now() + wait;
                while !servo.exited.load(Ordering::Acquire) && Instant::now() < deadline {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
        self.pause(&mut s);
        // The scheduler is stopped: no callback runs, the servo may go.
        s.entries.retain(|en| en.id != id);
        api.make_current_device(h);
        api.disable(super::ffi::HD_FORCE_OUTPUT);
        api.disable_device(h);
        let _ = api.drain_errors();
        self.resume(&mut s);
    }

    /// Unschedule every callback and stop the scheduler.
    fn pause(&self, s: &mut Sched) {
        if !s.running {
            return;
        }
        let api = self.api();
        for en in &mut s.entries {
            en.servo.grace_until_ns.store(u64::MAX, Ordering::Release);
            if let Some(handle) = en.handle.take() {
                if !en.servo.exited.load(Ordering::Acquire) {
                    api.unschedule(handle);
                }
            }
        }
        api.stop_scheduler();
        let _ = api.drain_errors();
        s.running = false;
    }

    /// Schedule every callback and start the scheduler, if there is any device.
    fn resume(&self, s: &mut Sched) {
        let _ = self.resume_checked(s, "");
    }

    fn resume_checked(&self, s: &mut Sched, device: &str) -> Result<(), OhError> {
        if s.running || s.entries.is_empty() {
            return Ok(());
        }
        let api = self.api();
        let _ = api.drain_errors();
        for en in &mut s.entries {
            if en.servo.stop.load(Ordering::Acquire) {
                continue;
            }
            // SAFETY: the pointer is the pointee of `en.servo`, an `Arc` kept in the registry
            // until the scheduler has been stopped after this callback was unscheduled (see the
            // module docs), so it outlives every run of the callback.
            let handle = unsafe {
                api.schedule_asynchronous(servo_callback, Arc::as_ptr(&en.servo).cast_mut().cast())
            };
            en.handle = Some(handle);
        }
        if let Some(e) = api.drain_errors() {
            return Err(OhError::Hd {
                call: "hdScheduleAsynchronous",
                device: device.to_owned(),
                code: e.error_code,
                internal: e.internal_error_code,
            });
        }
        api.start_scheduler();
        s.running = true;
        for en in &s.entries {
            // The watchdogs wait 100 ms (on each servo's clock) for the restarted scheduler.
            en.servo.grace_until_ns.store(
                en.servo.now_ns().saturating_add(100_000_000),
                Ordering::Release,
            );
        }
        if let Some(e) = api.drain_errors() {
            return Err(OhError::Hd {
                call: "hdStartScheduler",
                device: device.to_owned(),
                code: e.error_code,
                internal: e.internal_error_code,
            });
        }
        Ok(())
    }

    /// Whether the scheduler runs (for tests and diagnostics).
    pub(crate) fn scheduler_running(&self) -> bool {
        lock(&self.sched).running
    }
}
