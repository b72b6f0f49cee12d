//! The safety layer: between every controller and the devices.
//!
//! Every tick the supervisor asks it two things:
//!
//! 1. [`Safety::check_input`] — is the measured state sane? Non-finite values, the slave outside
//!    the safety box by more than the trip margin, the slave faster than the trip speed, a contact
//!    force above the trip force, a device silent past the watchdog deadline, or a device whose
//!    samples stopped advancing ([`StaleDetector`]) **trip**: the
//!    supervisor goes to Hold at once and refuses to leave Hold while the condition lasts.
//! 2. [`Safety::filter`] — make the active controller's command safe. A **limit clamps**: the
//!    command still goes out, limited, and the clamp is counted and reported as
//!    [`Event::Clamped`]. A **trip threshold** (non-finite command, setpoint further than the trip
//!    distance from the measured slave, or a **push**: the force the command asks for at the
//!    measured state before the force limit above `trip_push_force_n` while the slave stands
//!    still, for `trip_push_time_ms` — a slave blocked by something, which the contact estimate
//!    of a slave without a force sensor cannot show) replaces the command by a safe one and
//!    reports a trip.
//!
//! The clamps, in order, each on the output of the previous one (slave base frame):
//!
//! - gains `K`, `D` clamped to the slave's stable maxima (`DeviceInfo`);
//! - **workspace** (limit 0): setpoint `x_d` clamped into the safety box — the slave's workspace
//!   box shrunk by `workspace_margin_m`, intersected with the configured box;
//! - **speed** (limit 1): `|v_d| ≤ v_max`, and the setpoint moves at most `v_max · dt` per tick
//!   (`|x_d(k) − x_d(k−1)| ≤ v_max · dt`): no controller can make the setpoint jump;
//! - **force** (limit 2): the force the command asks for at the measured state,
//!   `F = K (x_d − x) + D (v_d − v) + F_ff`, is limited to `F_max` (the slave's peak force unless a
//!   lower `max_force_n` is set) by scaling `K`, `D` and `F_ff` by `α = F_max / |F|`, which leaves the
//!   setpoint (inside the box) unchanged and gives `|F| = F_max` exactly;
//!   `F_max` is derated by the slave's own thermal budget ([`ThermalBudget`], I²t between its peak
//!   and continuous forces from `DeviceInfo`), so a sustained push settles at the continuous force;
//! - **master force** (limit 3): the master's force limited by a thermal budget between its peak
//!   and continuous forces ([`ThermalBudget`]).
//!
//! The final check is the device's own: the slave command passes [`SlaveCommand::validate`] and
//! the master command [`MasterCommand::validate`] against their `DeviceInfo`; a command that does
//! not (which the clamps above make impossible) is replaced by the safe command and counted.
//!
//! The **safe command** is a hold at the last setpoint that went out, at rest, or
//! [`SlaveCommand::Idle`] if none ever did.
//!
//! Nothing here allocates. Clamps are logged (tracing, `debug`) when a limit starts clamping,
//! trips (`warn`) when they happen; the counts are in [`SafetyStats`].

mod stale;
mod watchdog;

pub use reprise_hal::ThermalBudget;
pub use stale::StaleDetector;
pub use watchdog::Watchdog;

use crate::tick::{Event, Events, TickInput, TripReason};
use reprise_hal::{DeviceInfo, ImpedanceCommand, MasterCommand, SlaveCommand, Vec3};
use serde::{Deserialize, Serialize};

/// Index of the workspace limit in [`Event::Clamped`].
pub const LIMIT_WORKSPACE: u8 = 0;
/// Index of the speed limit in [`Event::Clamped`].
pub const LIMIT_SPEED: u8 = 1;
/// Index of the slave force limit in [`Event::Clamped`].
pub const LIMIT_FORCE: u8 = 2;
/// Index of the master force limit in [`Event::Clamped`].
pub const LIMIT_MASTER_FORCE: u8 = 3;

/// `[safety]`: limits and trip thresholds. Device limits (workspace, peak and continuous force,
/// gains) come from the devices' `DeviceInfo`; these only tighten them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// The safety box is the slave's workspace box shrunk by this on every side, m (default 0.005).
    pub workspace_margin_m: f64,
    /// Optional lower corner that tightens the safety box further, slave frame, m (default none).
    pub workspace_min_m: Option<[f64; 3]>,
    /// Optional upper corner that tightens the safety box further, slave frame, m (default none).
    pub workspace_max_m: Option<[f64; 3]>,
    /// Trip when the measured slave is outside the safety box by more than this, m (default 0.02).
    pub workspace_trip_m: f64,
    /// Setpoint speed limit (clamp), m/s (default 0.6).
    pub max_speed_mps: f64,
    /// Trip when the measured slave speed exceeds this, m/s (default 1.5).
    pub trip_speed_mps: f64,
    /// Slave force limit (clamp), N; default none = the slave's peak force. Never above the peak.
    pub max_force_n: Option<f64>,
    /// Trip when the measured contact force exceeds this for longer than
    /// `trip_contact_time_ms`, N; default none = the slave's peak force (a contact harder than the
    /// slave can push back).
    pub trip_contact_force_n: Option<f64>,
    /// How long the contact force must stay above `trip_contact_force_n` to trip, ms (default
    /// 20: an impact's transient, shorter, does not trip; a push the slave cannot resist does).
    pub trip_contact_time_ms: f64,
    /// Trip when the force the active controller's command asks for at the measured state,
    /// before the force limit (`|K (x_d − x) + D (v_d − v) + F_ff|`), exceeds this while the slave
    /// moves slower than `trip_push_speed_mps`, for `trip_push_time_ms`, N (default 20): the
    /// slave is blocked by something it keeps being driven into. Range (0, 1000].
    pub trip_push_force_n: f64,
    /// Below this measured speed the slave counts as blocked for the push trip, m/s (default
    /// 0.01). Range (0, 1].
    pub trip_push_speed_mps: f64,
    /// How long the push must last to trip, ms (default 100). Range [0, 10 000].
    pub trip_push_time_ms: f64,
    /// Trip when a controller's setpoint is further than this from the measured slave, m
    /// (default 0.05).
    pub trip_tracking_error_m: f64,
    /// Watchdog deadline: a device silent longer than this trips, ms (default 20).
    pub watchdog_ms: f64,
    /// A device whose reads succeed but whose sample's stamp (device time or sequence number)
    /// has not advanced for this many consecutive ticks trips (`Stale`), ticks (default 5: 5 ms
    /// at 1 kHz; range 1 to 1000).
    pub stale_ticks: u32,
    /// How long the master may render its peak force from cold before it derates to its
    /// continuous force (thermal budget), s (default 2).
    pub master_peak_time_s: f64,
    /// The same for the slave: its force limit derates from its peak to its continuous force
    /// (I²t, `DeviceInfo::continuous_force_n`), s (default 2).
    pub slave_peak_time_s: f64,
}

impl SafetyConfig {
    /// Check every setting against its documented range, naming the key:
    /// `workspace_margin_m` [0, 0.1], `workspace_min_m`/`workspace_max_m` each coordinate in
    /// [−2, 2] with min < max, `workspace_trip_m` (0, 0.5], `max_speed_mps` (0, 5],
    /// `trip_speed_mps` (0, 10] and at least `max_speed_mps`, `max_force_n` (0, 1000],
    /// `trip_contact_force_n` (0, 1000], `trip_contact_time_ms` [0, 10 000],
    /// `trip_push_force_n` (0, 1000], `trip_push_speed_mps` (0, 1], `trip_push_time_ms`
    /// [0, 10 000], `trip_tracking_error_m` (0, 1], `watchdog_ms` (0, 10 000], `stale_ticks` [1, 1000],
    /// `master_peak_time_s` and `slave_peak_time_s` (0, 600].
    pub fn validate(&self) -> Result<(), SafetyError> {
        use crate::config::check_range as r;
        r(
            "safety.workspace_margin_m",
            self.workspace_margin_m,
            0.0,
            0.1,
            false,
            "[0, 0.1]",
        )?;
        for (key, c) in [
            ("safety.workspace_min_m", &self.workspace_min_m),
            ("safety.workspace_max_m", &self.workspace_max_m),
        ] {
            if let Some(c) = c {
                for v in c {
                    r(key, *v, -2.0, 2.0, false, "[-2, 2] per coordinate")?;
                }
            }
        }
        if let (Some(lo), Some(hi)) = (self.workspace_min_m, self.workspace_max_m) {
            for axis in 0..3 {
                if lo[axis] >= hi[axis] {
                    return Err(SafetyError::InvertedBox {
                        axis,
                        min_m: lo[axis],
                        max_m: hi[axis],
                    });
                }
            }
        }
        r(
            "safety.workspace_trip_m",
            self.workspace_trip_m,
            0.0,
            0.5,
            true,
            "(0, 0.5]",
        )?;
        r(
            "safety.max_speed_mps",
            self.max_speed_mps,
            0.0,
            5.0,
            true,
            "(0, 5]",
        )?;
        r(
            "safety.trip_speed_mps",
            self.trip_speed_mps,
            0.0,
            10.0,
            true,
            "(0, 10]",
        )?;
        r(
            "safety.trip_speed_mps",
            self.trip_speed_mps,
            self.max_speed_mps,
            10.0,
            false,
            "[safety.max_speed_mps, 10]",
        )?;
        if let Some(f) = self.max_force_n {
            r("safety.max_force_n", f, 0.0, 1000.0, true, "(0, 1000]")?;
        }
        if let Some(f) = self.trip_contact_force_n {
            r(
                "safety.trip_contact_force_n",
                f,
                0.0,
                1000.0,
                true,
                "(0, 1000]",
            )?;
        }
        r(
            "safety.trip_contact_time_ms",
            self.trip_contact_time_ms,
            0.0,
            10_000.0,
            false,
            "[0, 10000]",
        )?;
        r(
            "safety.trip_push_force_n",
            self.trip_push_force_n,
            0.0,
            1000.0,
            true,
            "(0, 1000]",
        )?;
        r(
            "safety.trip_push_speed_mps",
            self.trip_push_speed_mps,
            0.0,
            1.0,
            true,
            "(0, 1]",
        )?;
        r(
            "safety.trip_push_time_ms",
            self.trip_push_time_ms,
            0.0,
            10_000.0,
            false,
            "[0, 10000]",
        )?;
        r(
            "safety.trip_tracking_error_m",
            self.trip_tracking_error_m,
            0.0,
            1.0,
            true,
            "(0, 1]",
        )?;
        r(
            "safety.watchdog_ms",
            self.watchdog_ms,
            0.0,
            10_000.0,
            true,
            "(0, 10000]",
        )?;
        r(
            "safety.stale_ticks",
            f64::from(self.stale_ticks),
            1.0,
            1000.0,
            false,
            "[1, 1000]",
        )?;
        r(
            "safety.master_peak_time_s",
            self.master_peak_time_s,
            0.0,
            600.0,
            true,
            "(0, 600]",
        )?;
        r(
            "safety.slave_peak_time_s",
            self.slave_peak_time_s,
            0.0,
            600.0,
            true,
            "(0, 600]",
        )?;
        Ok(())
    }
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            workspace_margin_m: 0.005,
            workspace_min_m: None,
            workspace_max_m: None,
            workspace_trip_m: 0.02,
            max_speed_mps: 0.6,
            trip_speed_mps: 1.5,
            max_force_n: None,
            trip_contact_force_n: None,
            trip_contact_time_ms: 20.0,
            trip_push_force_n: 20.0,
            trip_push_speed_mps: 0.01,
            trip_push_time_ms: 100.0,
            trip_tracking_error_m: 0.05,
            watchdog_ms: 20.0,
            stale_ticks: 5,
            master_peak_time_s: 2.0,
            slave_peak_time_s: 2.0,
        }
    }
}

/// A configuration the safety layer cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyError {
    /// A setting is outside its documented range.
    #[error(transparent)]
    Range(#[from] crate::config::RangeError),
    /// The force limit is above the slave's peak force.
    #[error("safety.max_force_n = {limit_n} N is above the slave's peak force {peak_n} N ({device}): lower it or leave it unset (= the peak)")]
    AboveRating {
        /// The configured limit, N.
        limit_n: f64,
        /// The device's peak force, N.
        peak_n: f64,
        /// The device.
        device: String,
    },
    /// The configured box corners are inverted.
    #[error("safety.workspace_min_m[{axis}] = {min_m} is not below safety.workspace_max_m[{axis}] = {max_m}")]
    InvertedBox {
        /// 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// Lower corner, m.
        min_m: f64,
        /// Upper corner, m.
        max_m: f64,
    },
    /// The safety box is empty.
    #[error("the safety box is empty on axis {axis}: [{min_m}, {max_m}] m (check safety.workspace_* and the slave's workspace)")]
    EmptyBox {
        /// 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// Lower bound, m.
        min_m: f64,
        /// Upper bound, m.
        max_m: f64,
    },
}

/// Clamp and trip counters since construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SafetyStats {
    /// Ticks whose setpoint was clamped into the safety box.
    pub workspace_clamps: u64,
    /// Ticks whose setpoint speed or step was clamped.
    pub speed_clamps: u64,
    /// Ticks whose slave force (or gains) was clamped.
    pub force_clamps: u64,
    /// Ticks whose master force was clamped.
    pub master_force_clamps: u64,
    /// Trips (each trip condition counted once when it starts).
    pub trips: u64,
    /// Commands that failed the device's own validation after the clamps (must stay 0).
    pub validation_failures: u64,
    /// Trips by reason, indexed by [`TripReason::code`]: non-finite, workspace, speed, force,
    /// watchdog, device fault, tracking error, stale.
    pub trips_by_reason: [u64; TripReason::ALL.len()],
}

impl SafetyStats {
    /// All clamps.
    pub fn clamps(&self) -> u64 {
        self.workspace_clamps + self.speed_clamps + self.force_clamps + self.master_force_clamps
    }
}

/// What [`Safety::filter`] lets out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// The slave command, limited; always passes `SlaveCommand::validate`.
    pub slave: SlaveCommand,
    /// The master command, limited; always passes `MasterCommand::validate`.
    pub master: MasterCommand,
    /// A trip threshold was crossed: the supervisor must go to Hold.
    pub trip: Option<TripReason>,
}

fn reason_index(r: TripReason) -> usize {
    usize::from(r.code())
}

/// Whether `condition` has held without a break since `*since` for at least `time_s` at time
/// `t_s`; `*since` is the start of the current run (reset when the condition breaks).
fn held_for(since: &mut Option<f64>, condition: bool, t_s: f64, time_s: f64) -> bool {
    if condition {
        let t0 = *since.get_or_insert(t_s);
        t_s - t0 >= time_s
    } else {
        *since = None;
        false
    }
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The safety layer. One per supervisor.
#[derive(Debug, Clone)]
pub struct Safety {
    cfg: SafetyConfig,
    slave_info: DeviceInfo,
    master_info: DeviceInfo,
    box_min_m: Vec3,
    box_max_m: Vec3,
    max_force_n: f64,
    thermal: ThermalBudget,
    slave_thermal: ThermalBudget,
    trip_contact_force_n: f64,
    contact_since_s: Option<f64>,
    push_since_s: Option<f64>,
    requested_force_n: f64,
    slave_watchdog: Watchdog,
    master_watchdog: Watchdog,
    slave_stale: StaleDetector,
    master_stale: StaleDetector,
    last_setpoint_m: Option<Vec3>,
    input_trip: Option<TripReason>,
    command_trip: Option<TripReason>,
    clamping: [bool; 4],
    stats: SafetyStats,
}

impl Safety {
    /// A safety layer for the slave `slave_info` and master `master_info`.
    pub fn new(
        cfg: &SafetyConfig,
        slave_info: &DeviceInfo,
        master_info: &DeviceInfo,
    ) -> Result<Self, SafetyError> {
        cfg.validate()?;
        if let Some(f) = cfg.max_force_n {
            if f > slave_info.peak_force_n {
                return Err(SafetyError::AboveRating {
                    limit_n: f,
                    peak_n: slave_info.peak_force_n,
                    device: slave_info.name.clone(),
                });
            }
        }
        let margin = Vec3::repeat(cfg.workspace_margin_m);
        let mut lo = slave_info.workspace_min_m + margin;
        let mut hi = slave_info.workspace_max_m - margin;
        if let Some(m) = cfg.workspace_min_m {
            lo = lo.sup(&Vec3::from(m));
        }
        if let Some(m) = cfg.workspace_max_m {
            hi = hi.inf(&Vec3::from(m));
        }
        for axis in 0..3 {
            if !(lo[axis].is_finite() && hi[axis].is_finite() && lo[axis] < hi[axis]) {
                return Err(SafetyError::EmptyBox {
                    axis,
                    min_m: lo[axis],
                    max_m: hi[axis],
                });
            }
        }
        let peak = slave_info.peak_force_n;
        let max_force_n = cfg.max_force_n.unwrap_or(peak);
        Ok(Self {
            cfg: cfg.clone(),
            slave_info: slave_info.clone(),
            master_info: master_info.clone(),
            box_min_m: lo,
            box_max_m: hi,
            max_force_n,
            thermal: ThermalBudget::new(
                master_info.peak_force_n,
                master_info.continuous_force_n,
                cfg.master_peak_time_s,
            ),
            slave_thermal: ThermalBudget::new(
                slave_info.peak_force_n,
                slave_info.continuous_force_n,
                cfg.slave_peak_time_s,
            ),
            trip_contact_force_n: cfg.trip_contact_force_n.unwrap_or(peak),
            contact_since_s: None,
            push_since_s: None,
            requested_force_n: 0.0,
            slave_watchdog: Watchdog::default(),
            master_watchdog: Watchdog::default(),
            slave_stale: StaleDetector::default(),
            master_stale: StaleDetector::default(),
            last_setpoint_m: None,
            input_trip: None,
            command_trip: None,
            clamping: [false; 4],
            stats: SafetyStats::default(),
        })
    }

    /// The safety box, slave base frame, m: (lower corner, upper corner).
    pub fn safety_box_m(&self) -> (Vec3, Vec3) {
        (self.box_min_m, self.box_max_m)
    }

    /// The slave force limit, N.
    pub fn max_force_n(&self) -> f64 {
        self.max_force_n
    }

    /// Counters.
    pub fn stats(&self) -> &SafetyStats {
        &self.stats
    }

    /// The master's thermal budget.
    pub fn master_thermal(&self) -> &ThermalBudget {
        &self.thermal
    }

    /// The slave's thermal budget.
    pub fn slave_thermal(&self) -> &ThermalBudget {
        &self.slave_thermal
    }

    /// The contact force above which the input check trips, N.
    pub fn trip_contact_force_n(&self) -> f64 {
        self.trip_contact_force_n
    }

    /// The force the last filtered slave command asked for at the measured state before the
    /// force limit, N (0 for `Idle`, a refused command or a non-finite measurement). The push
    /// trip fires when this stays above `trip_push_force_n` while the slave moves slower than
    /// `trip_push_speed_mps`, for `trip_push_time_ms`.
    pub fn requested_force_n(&self) -> f64 {
        self.requested_force_n
    }

    /// Forget the last setpoint: the next command is not rate-limited against it. Called when the
    /// supervisor goes to Hold after a trip, so the hold setpoint lands on the measured slave at
    /// once instead of walking there from a setpoint that may have caused the trip.
    pub fn reseed(&mut self) {
        self.last_setpoint_m = None;
    }

    /// Check the measured state of this tick. `watch_master`: the active controller listens to the
    /// master (teleoperation, takeover detection), so its silence and its non-finite values trip
    /// too. Returns the trip condition that holds now, if any; each condition is counted, logged
    /// and reported ([`Event::Tripped`]) once, when it starts.
    pub fn check_input(
        &mut self,
        input: &TickInput,
        watch_master: bool,
        events: &mut Events,
    ) -> Option<TripReason> {
        let deadline_s = self.cfg.watchdog_ms * 1e-3;
        let slave_silent = self
            .slave_watchdog
            .observe(input.slave_fresh, input.t_s, deadline_s);
        let master_silent = self
            .master_watchdog
            .observe(input.master_fresh, input.t_s, deadline_s);
        let s = &input.slave;
        let m = &input.master;
        let limit = self.cfg.stale_ticks;
        let pushed = held_for(
            &mut self.contact_since_s,
            s.contact_force_n.norm() > self.trip_contact_force_n,
            input.t_s,
            self.cfg.trip_contact_time_ms * 1e-3,
        );
        let slave_stale = self.slave_stale.observe(input.slave_fresh, &s.stamp, limit);
        let master_stale = self
            .master_stale
            .observe(input.master_fresh, &m.stamp, limit);
        let reason = if slave_silent || (watch_master && master_silent) {
            Some(TripReason::Watchdog)
        } else if slave_stale || (watch_master && master_stale) {
            Some(TripReason::Stale)
        } else if !(finite(&s.position_m) && finite(&s.velocity_mps) && finite(&s.contact_force_n))
            || (watch_master && !(finite(&m.position_m) && finite(&m.velocity_mps)))
        {
            Some(TripReason::NonFinite)
        } else if self.distance_outside_box_m(&s.position_m) > self.cfg.workspace_trip_m {
            Some(TripReason::Workspace)
        } else if s.velocity_mps.norm() > self.cfg.trip_speed_mps {
            Some(TripReason::Speed)
        } else if pushed {
            Some(TripReason::Force)
        } else {
            None
        };
        // Reported once when the condition starts (or changes); a condition that clears re-arms.
        if let Some(r) = reason {
            if self.input_trip != Some(r) {
                self.report_trip(r, events);
            }
        }
        self.input_trip = reason;
        reason
    }

    /// Make `slave` and `master` (the active controller's commands) safe for this tick.
    pub fn filter(
        &mut self,
        slave: SlaveCommand,
        master: MasterCommand,
        input: &TickInput,
        events: &mut Events,
    ) -> Filtered {
        let mut trip = None;
        let mut clamped = [false; 4];
        self.requested_force_n = 0.0;

        // Master: finite, then the thermal budget (peak → continuous).
        let master = if finite(&master.force_n) {
            let (f, c) = self.thermal.apply(master.force_n, input.dt_s);
            clamped[LIMIT_MASTER_FORCE as usize] = c;
            MasterCommand { force_n: f }
        } else {
            trip = Some(TripReason::NonFinite);
            self.thermal.apply(Vec3::zeros(), input.dt_s);
            MasterCommand::zero()
        };
        let master = if master.validate(&self.master_info).is_ok() {
            master
        } else {
            self.stats.validation_failures += 1;
            MasterCommand::zero()
        };

        let slave = match slave {
            SlaveCommand::Idle => {
                self.last_setpoint_m = None;
                SlaveCommand::Idle
            }
            SlaveCommand::Impedance(c) => match self.limit_impedance(c, input, &mut clamped) {
                Ok(c) => SlaveCommand::Impedance(c),
                Err(r) => {
                    trip = trip.or(Some(r));
                    self.safe_command(input)
                }
            },
        };
        // Blocked: the command asks for more than the push threshold while the slave stands still.
        let blocked = held_for(
            &mut self.push_since_s,
            self.requested_force_n > self.cfg.trip_push_force_n
                && input.slave.velocity_mps.norm() < self.cfg.trip_push_speed_mps,
            input.t_s,
            self.cfg.trip_push_time_ms * 1e-3,
        );
        let slave = if blocked {
            trip = trip.or(Some(TripReason::Force));
            self.safe_command(input)
        } else {
            slave
        };
        let slave = if slave.validate(&self.slave_info).is_ok() {
            slave
        } else {
            self.stats.validation_failures += 1;
            trip = trip.or(Some(TripReason::NonFinite));
            self.safe_command(input)
        };
        if let SlaveCommand::Impedance(c) = &slave {
            self.last_setpoint_m = Some(c.position_m);
        }
        // The slave's windings heat with the force this command asks for at the measured state.
        let rendered_n = match &slave {
            SlaveCommand::Impedance(c) => {
                let f = c
                    .force_at(&input.slave.position_m, &input.slave.velocity_mps)
                    .norm();
                if f.is_finite() {
                    f.min(self.slave_info.peak_force_n)
                } else {
                    c.feedforward_n.norm()
                }
            }
            SlaveCommand::Idle => 0.0,
        };
        self.slave_thermal.heat(rendered_n, input.dt_s);

        for (i, &c) in clamped.iter().enumerate() {
            if c {
                let limit = i as u8;
                match limit {
                    LIMIT_WORKSPACE => self.stats.workspace_clamps += 1,
                    LIMIT_SPEED => self.stats.speed_clamps += 1,
                    LIMIT_FORCE => self.stats.force_clamps += 1,
                    _ => self.stats.master_force_clamps += 1,
                }
                events.push(Event::Clamped { limit });
                if !self.clamping[i] {
                    tracing::debug!(limit, "safety: limit started clamping");
                }
            }
        }
        self.clamping = clamped;

        if let Some(r) = trip {
            if self.command_trip != Some(r) {
                self.report_trip(r, events);
            }
        }
        self.command_trip = trip;
        Filtered {
            slave,
            master,
            trip,
        }
    }

    /// The safe command: a hold at rest on the measured slave position (clamped into the safety
    /// box, force-limited), or at the last setpoint that went out when the measurement is not
    /// finite, or [`SlaveCommand::Idle`] when neither exists.
    pub fn safe_command(&self, input: &TickInput) -> SlaveCommand {
        let x = input.slave.position_m;
        let p = if finite(&x) {
            x.sup(&self.box_min_m).inf(&self.box_max_m)
        } else {
            match self.last_setpoint_m {
                Some(p) if finite(&p) => p,
                _ => return SlaveCommand::Idle,
            }
        };
        let k = Vec3::repeat(self.slave_info.max_stiffness_n_per_m.clamp(0.0, 500.0));
        let d = Vec3::repeat(self.slave_info.max_damping_ns_per_m.clamp(0.0, 10.0));
        let mut c = ImpedanceCommand::hold(p, k, d);
        let mut ignored = [false; 4];
        self.limit_force(&mut c, input, &mut ignored);
        SlaveCommand::Impedance(c)
    }

    /// How far `p` is outside the safety box, m (0 inside).
    pub fn distance_outside_box_m(&self, p: &Vec3) -> f64 {
        let below = (self.box_min_m - p).sup(&Vec3::zeros());
        let above = (p - self.box_max_m).sup(&Vec3::zeros());
        (below + above).norm()
    }

    fn report_trip(&mut self, r: TripReason, events: &mut Events) {
        self.stats.trips += 1;
        if let Some(n) = self.stats.trips_by_reason.get_mut(reason_index(r)) {
            *n += 1;
        }
        events.push(Event::Tripped(r));
        tracing::warn!(reason = ?r, "safety: trip");
    }

    fn limit_impedance(
        &mut self,
        mut c: ImpedanceCommand,
        input: &TickInput,
        clamped: &mut [bool; 4],
    ) -> Result<ImpedanceCommand, TripReason> {
        let all_finite = finite(&c.position_m)
            && finite(&c.velocity_mps)
            && finite(&c.stiffness_n_per_m)
            && finite(&c.damping_ns_per_m)
            && finite(&c.feedforward_n);
        if !all_finite {
            return Err(TripReason::NonFinite);
        }
        let x = input.slave.position_m;
        let v = input.slave.velocity_mps;
        let measured_ok = finite(&x) && finite(&v);
        if measured_ok && (c.position_m - x).norm() > self.cfg.trip_tracking_error_m {
            return Err(TripReason::TrackingError);
        }

        // Gains within the device's stable range (a configuration error otherwise; counted as
        // a force clamp).
        let k_max = self.slave_info.max_stiffness_n_per_m.max(0.0);
        let d_max = self.slave_info.max_damping_ns_per_m.max(0.0);
        let k = c.stiffness_n_per_m.map(|g| g.clamp(0.0, k_max));
        let d = c.damping_ns_per_m.map(|g| g.clamp(0.0, d_max));
        if k != c.stiffness_n_per_m || d != c.damping_ns_per_m {
            clamped[LIMIT_FORCE as usize] = true;
            c.stiffness_n_per_m = k;
            c.damping_ns_per_m = d;
        }

        // Workspace.
        let p = c.position_m.sup(&self.box_min_m).inf(&self.box_max_m);
        if p != c.position_m {
            clamped[LIMIT_WORKSPACE as usize] = true;
            c.position_m = p;
        }

        // Speed: the setpoint velocity, and the setpoint step per tick.
        let v_max = self.cfg.max_speed_mps;
        let speed = c.velocity_mps.norm();
        if speed > v_max {
            clamped[LIMIT_SPEED as usize] = true;
            c.velocity_mps *= v_max / speed;
        }
        if let Some(last) = self.last_setpoint_m {
            let step_max = v_max * input.dt_s.max(0.0);
            let step = c.position_m - last;
            let n = step.norm();
            if n > step_max {
                clamped[LIMIT_SPEED as usize] = true;
                // A point on the segment between two points of the (convex) box stays inside it.
                c.position_m = last + step * (step_max / n);
            }
        }

        // What the command asks for at the measured state before the force limit: it keeps
        // growing while a blocked slave's setpoint goes on (the push trip in `filter`).
        if measured_ok {
            self.requested_force_n = c.force_at(&x, &v).norm();
        }
        self.limit_force(&mut c, input, clamped);
        Ok(c)
    }

    /// Force at the measured state within the limit, by scaling `K`, `D` and `F_ff` (the
    /// feed-forward alone within the limit as well).
    fn limit_force(&self, c: &mut ImpedanceCommand, input: &TickInput, clamped: &mut [bool; 4]) {
        let x = input.slave.position_m;
        let v = input.slave.velocity_mps;
        let measured_ok = finite(&x) && finite(&v);
        // The configured limit, derated by the slave's thermal budget (peak → continuous).
        let f_max = self.max_force_n.min(self.slave_thermal.limit_n());
        let ff = c.feedforward_n.norm();
        if ff > f_max {
            clamped[LIMIT_FORCE as usize] = true;
            c.feedforward_n *= f_max / ff;
        }
        if measured_ok {
            let f = c.force_at(&x, &v).norm();
            if f > f_max {
                clamped[LIMIT_FORCE as usize] = true;
                let alpha = f_max / f;
                c.stiffness_n_per_m *= alpha;
                c.damping_ns_per_m *= alpha;
                c.feedforward_n *= alpha;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use reprise_hal::{MasterState, SlaveState};

    fn infos() -> (DeviceInfo, DeviceInfo) {
        (
            DeviceInfo::phantom_premium_15a("s", "test"),
            DeviceInfo::phantom_omni("m", "test"),
        )
    }

    fn input(t_s: f64, slave_p: Vec3) -> TickInput {
        let tick = (t_s * 1e3).round() as u64;
        let stamp = reprise_hal::Stamp {
            device_time_ns: tick * 1_000_000 + 1,
            seq: tick + 1,
        };
        TickInput {
            tick,
            t_s,
            dt_s: 1e-3,
            master: MasterState {
                stamp,
                ..MasterState::default()
            },
            slave: SlaveState {
                stamp,
                position_m: slave_p,
                ..SlaveState::default()
            },
            master_fresh: true,
            slave_fresh: true,
        }
    }

    fn imp(p: Vec3, k: f64) -> SlaveCommand {
        SlaveCommand::Impedance(ImpedanceCommand::hold(
            p,
            Vec3::repeat(k),
            Vec3::repeat(5.0),
        ))
    }

    fn setpoint(c: &SlaveCommand) -> Vec3 {
        match c {
            SlaveCommand::Impedance(c) => c.position_m,
            SlaveCommand::Idle => panic!("expected an impedance command"),
        }
    }

    fn clamped(ev: &Events, limit: u8) -> bool {
        ev.iter().any(|e| *e == Event::Clamped { limit })
    }

    #[test]
    fn a_setpoint_outside_the_box_is_clamped_onto_it_and_reported() {
        let (s, m) = infos();
        let cfg = SafetyConfig {
            trip_tracking_error_m: 1.0,
            max_speed_mps: 5.0,
            trip_speed_mps: 10.0,
            ..SafetyConfig::default()
        };
        let mut safety = Safety::new(&cfg, &s, &m).unwrap();
        let (_, hi) = safety.safety_box_m();
        let mut ev = Events::default();
        let x = Vec3::new(hi.x - 0.001, 0.0, 0.0);
        let out = safety.filter(
            imp(Vec3::new(hi.x + 0.01, 0.0, 0.0), 100.0),
            MasterCommand::zero(),
            &input(0.0, x),
            &mut ev,
        );
        assert_eq!(setpoint(&out.slave).x, hi.x);
        assert!(clamped(&ev, LIMIT_WORKSPACE));
        assert_eq!(out.trip, None);
        assert_eq!(safety.stats().workspace_clamps, 1);
        assert!(out.slave.validate(&s).is_ok());
    }

    #[test]
    fn the_setpoint_never_steps_more_than_the_speed_limit_times_the_period() {
        let (s, m) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &s, &m).unwrap();
        let mut ev = Events::default();
        safety.filter(
            imp(Vec3::zeros(), 100.0),
            MasterCommand::zero(),
            &input(0.0, Vec3::zeros()),
            &mut ev,
        );
        let out = safety.filter(
            imp(Vec3::new(0.01, 0.0, 0.0), 100.0),
            MasterCommand::zero(),
            &input(1e-3, Vec3::zeros()),
            &mut ev,
        );
        let step = setpoint(&out.slave).norm();
        assert!((step - 0.6 * 1e-3).abs() < 1e-12, "{step}");
        assert!(clamped(&ev, LIMIT_SPEED));
    }

    #[test]
    fn the_force_at_the_measured_state_is_limited_to_the_peak_by_scaling_the_gains() {
        let (s, m) = infos();
        let cfg = SafetyConfig {
            max_speed_mps: 5.0,
            trip_speed_mps: 10.0,
            ..SafetyConfig::default()
        };
        let mut safety = Safety::new(&cfg, &s, &m).unwrap();
        let mut ev = Events::default();
        // 3000 N/m × 20 mm = 60 N asked, 8.5 N allowed.
        let inp = input(0.0, Vec3::zeros());
        let out = safety.filter(
            imp(Vec3::new(0.0, 0.02, 0.0), 3000.0),
            MasterCommand::zero(),
            &inp,
            &mut ev,
        );
        let SlaveCommand::Impedance(c) = out.slave else {
            panic!()
        };
        let f = c
            .force_at(&inp.slave.position_m, &inp.slave.velocity_mps)
            .norm();
        assert!((f - s.peak_force_n).abs() < 1e-9, "{f}");
        assert_eq!(c.position_m, Vec3::new(0.0, 0.02, 0.0));
        assert!(clamped(&ev, LIMIT_FORCE));
    }

    #[test]
    fn non_finite_commands_trip_and_the_safe_command_goes_out_instead() {
        let (s, m) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &s, &m).unwrap();
        let mut ev = Events::default();
        let p = Vec3::new(0.0, 0.01, 0.0);
        safety.filter(
            imp(p, 100.0),
            MasterCommand::zero(),
            &input(0.0, p),
            &mut ev,
        );
        let out = safety.filter(
            imp(Vec3::new(f64::NAN, 0.0, 0.0), 100.0),
            MasterCommand::zero(),
            &input(1e-3, p),
            &mut ev,
        );
        assert_eq!(out.trip, Some(TripReason::NonFinite));
        assert_eq!(setpoint(&out.slave), p);
        assert!(ev
            .iter()
            .any(|e| *e == Event::Tripped(TripReason::NonFinite)));
        let out = safety.filter(
            SlaveCommand::Idle,
            MasterCommand {
                force_n: Vec3::new(f64::INFINITY, 0.0, 0.0),
            },
            &input(2e-3, p),
            &mut ev,
        );
        assert_eq!(out.trip, Some(TripReason::NonFinite));
        assert_eq!(out.master, MasterCommand::zero());
    }

    #[test]
    fn a_setpoint_far_from_the_slave_trips_on_tracking_error() {
        let (s, m) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &s, &m).unwrap();
        let mut ev = Events::default();
        let out = safety.filter(
            imp(Vec3::new(0.0, 0.06, 0.0), 100.0),
            MasterCommand::zero(),
            &input(0.0, Vec3::zeros()),
            &mut ev,
        );
        assert_eq!(out.trip, Some(TripReason::TrackingError));
        assert!(out.slave.validate(&s).is_ok());
    }

    #[test]
    fn a_sustained_slave_push_derates_from_the_peak_to_the_continuous_force() {
        let (si, mi) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &si, &mi).unwrap();
        let p = Vec3::new(0.0, -0.03, 0.0);
        let mut ev = Events::default();
        // A setpoint 3 cm away with K = 1000 N/m asks for 30 N, every tick, for 20 s.
        let mut first = None;
        let mut last = 0.0;
        for k in 0..20_000 {
            let inp = input(k as f64 * 1e-3, p);
            let out = safety.filter(
                imp(p + Vec3::new(0.03, 0.0, 0.0), 1000.0),
                MasterCommand::zero(),
                &inp,
                &mut ev,
            );
            ev.clear();
            let SlaveCommand::Impedance(c) = out.slave else {
                panic!("{out:?}")
            };
            let f = c
                .force_at(&inp.slave.position_m, &inp.slave.velocity_mps)
                .norm();
            first.get_or_insert(f);
            last = f;
        }
        // Cold: the peak (8.5 N); hot: the continuous rating (1.4 N), from the DeviceInfo.
        assert!((first.unwrap() - si.peak_force_n).abs() < 1e-9, "{first:?}");
        // (the I²t limit approaches it asymptotically: within 0.15 N after 20 s).
        assert!(
            last >= si.continuous_force_n - 1e-9 && last < si.continuous_force_n + 0.15,
            "{last}"
        );
    }

    #[test]
    fn the_default_contact_trip_is_the_slave_peak_and_can_trip() {
        let (si, mi) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &si, &mi).unwrap();
        assert_eq!(safety.trip_contact_force_n(), si.peak_force_n);
        let mut ev = Events::default();
        let mut at = |k: u32, f: f64, safety: &mut Safety| {
            let mut inp = input(f64::from(k) * 1e-3, Vec3::new(0.0, -0.03, 0.0));
            inp.slave.contact_force_n = Vec3::new(0.0, f, 0.0);
            safety.check_input(&inp, false, &mut ev)
        };
        // An impact above the peak for 10 ms does not trip; a push for 20 ms does.
        for k in 0..10 {
            assert_eq!(at(k, si.peak_force_n + 3.0, &mut safety), None);
        }
        assert_eq!(at(10, 1.0, &mut safety), None);
        let first = (100..200)
            .find(|&k| at(k, si.peak_force_n + 0.5, &mut safety) == Some(TripReason::Force));
        assert!(matches!(first, Some(120..=121)), "{first:?}");
    }

    /// A command asking for `k · 25 mm` at a slave standing (or moving at `v`) at `p`, from
    /// `t0_ms` for `n` ticks: the tick of the first trip, if any, and the command that went out.
    fn push(
        safety: &mut Safety,
        k: f64,
        v: Vec3,
        t0_ms: u32,
        n: u32,
    ) -> Option<(u32, SlaveCommand)> {
        let p = Vec3::new(0.0, -0.03, 0.0);
        let mut ev = Events::default();
        (t0_ms..t0_ms + n).find_map(|t| {
            let mut inp = input(f64::from(t) * 1e-3, p);
            inp.slave.velocity_mps = v;
            let c = SlaveCommand::Impedance(ImpedanceCommand {
                velocity_mps: v,
                ..ImpedanceCommand::hold(
                    p + Vec3::new(0.0, -0.025, 0.0),
                    Vec3::repeat(k),
                    Vec3::repeat(16.0),
                )
            });
            let out = safety.filter(c, MasterCommand::zero(), &inp, &mut ev);
            ev.clear();
            (out.trip == Some(TripReason::Force)).then_some((t, out.slave))
        })
    }

    #[test]
    fn a_blocked_slave_asked_for_more_than_the_push_force_trips_after_the_push_time() {
        let (si, mi) = infos();
        let cfg = SafetyConfig::default();
        let mut safety = Safety::new(&cfg, &si, &mi).unwrap();
        // 1200 N/m × 25 mm = 30 N asked of a slave that does not move: above 20 N for 100 ms.
        let (at, out) = push(&mut safety, 1200.0, Vec3::zeros(), 0, 500).expect("a trip");
        assert!((100..=101).contains(&at), "{at}");
        assert!((safety.requested_force_n() - 30.0).abs() < 1e-9);
        // The trip's command is the safe one: a hold on the measured slave.
        assert_eq!(setpoint(&out), Vec3::new(0.0, -0.03, 0.0));
        assert_eq!(
            safety.stats().trips_by_reason[usize::from(TripReason::Force.code())],
            1
        );
    }

    #[test]
    fn a_push_below_the_threshold_or_a_moving_slave_never_trips_and_a_break_restarts_the_time() {
        let (si, mi) = infos();
        let cfg = SafetyConfig::default();
        // 700 N/m × 25 mm = 17.5 N: below the 20 N threshold, for 2 s.
        let mut safety = Safety::new(&cfg, &si, &mi).unwrap();
        assert!(push(&mut safety, 700.0, Vec3::zeros(), 0, 2000).is_none());
        // 30 N asked of a slave moving at 2 cm/s (faster than `trip_push_speed_mps`): it is
        // being dragged, not blocked.
        let mut safety = Safety::new(&cfg, &si, &mi).unwrap();
        let v = Vec3::new(0.02, 0.0, 0.0);
        assert!(push(&mut safety, 1200.0, v, 0, 2000).is_none());
        // 99 ms blocked, one tick moving, then blocked again: the time starts again.
        let mut safety = Safety::new(&cfg, &si, &mi).unwrap();
        assert!(push(&mut safety, 1200.0, Vec3::zeros(), 0, 99).is_none());
        assert!(push(&mut safety, 1200.0, v, 99, 1).is_none());
        let at = push(&mut safety, 1200.0, Vec3::zeros(), 100, 500).map(|(t, _)| t);
        assert!(matches!(at, Some(200..=201)), "{at:?}");
    }

    #[test]
    fn the_watchdog_trips_once_per_silence_after_the_deadline() {
        let (s, m) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &s, &m).unwrap();
        let mut ev = Events::default();
        let mut first = None;
        for k in 0..100u32 {
            let mut inp = input(f64::from(k) * 1e-3, Vec3::zeros());
            inp.slave_fresh = k < 10;
            if safety.check_input(&inp, true, &mut ev) == Some(TripReason::Watchdog)
                && first.is_none()
            {
                first = Some(k);
            }
        }
        // Silent from tick 10; the first tick more than 20 ms later is tick 31.
        assert_eq!(first, Some(31));
        assert_eq!(safety.stats().trips, 1);
        assert_eq!(
            ev.iter()
                .filter(|e| **e == Event::Tripped(TripReason::Watchdog))
                .count(),
            1
        );
    }

    #[test]
    fn a_master_silence_trips_only_when_the_master_is_listened_to() {
        let (s, m) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &s, &m).unwrap();
        let mut ev = Events::default();
        for k in 0..50u32 {
            let mut inp = input(f64::from(k) * 1e-3, Vec3::zeros());
            inp.master_fresh = false;
            assert_eq!(safety.check_input(&inp, false, &mut ev), None);
        }
        let mut inp = input(0.06, Vec3::zeros());
        inp.master_fresh = false;
        assert_eq!(
            safety.check_input(&inp, true, &mut ev),
            Some(TripReason::Watchdog)
        );
    }

    #[test]
    fn measured_limit_violations_trip_with_their_reason() {
        let (s, m) = infos();
        // One input checked again and again: its stamp does not advance, which is not the
        // point here.
        let cfg = SafetyConfig {
            stale_ticks: 1000,
            ..SafetyConfig::default()
        };
        let mut safety = Safety::new(&cfg, &s, &m).unwrap();
        let mut ev = Events::default();
        let mut inp = input(0.0, Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(
            safety.check_input(&inp, false, &mut ev),
            Some(TripReason::Workspace)
        );
        inp.slave.position_m = Vec3::zeros();
        inp.slave.velocity_mps = Vec3::new(2.0, 0.0, 0.0);
        assert_eq!(
            safety.check_input(&inp, false, &mut ev),
            Some(TripReason::Speed)
        );
        inp.slave.velocity_mps = Vec3::zeros();
        inp.slave.contact_force_n = Vec3::new(0.0, 20.0, 0.0);
        // Above the trip force for `trip_contact_time_ms` (20 ms).
        let t0 = inp.t_s;
        assert_eq!(safety.check_input(&inp, false, &mut ev), None);
        inp.t_s = t0 + 0.021;
        assert_eq!(
            safety.check_input(&inp, false, &mut ev),
            Some(TripReason::Force)
        );
        inp.t_s = t0;
        inp.slave.contact_force_n = Vec3::new(0.0, f64::NAN, 0.0);
        assert_eq!(
            safety.check_input(&inp, false, &mut ev),
            Some(TripReason::NonFinite)
        );
        inp.slave.contact_force_n = Vec3::zeros();
        assert_eq!(safety.check_input(&inp, false, &mut ev), None);
        assert_eq!(safety.stats().trips, 4);
    }

    #[test]
    fn the_master_force_is_limited_to_the_peak_then_derated_to_the_continuous_force() {
        let (s, m) = infos();
        let mut safety = Safety::new(&SafetyConfig::default(), &s, &m).unwrap();
        let mut ev = Events::default();
        let push = MasterCommand {
            force_n: Vec3::new(0.0, 0.0, 10.0),
        };
        let first = safety.filter(
            SlaveCommand::Idle,
            push,
            &input(0.0, Vec3::zeros()),
            &mut ev,
        );
        assert!((first.master.force_n.norm() - m.peak_force_n).abs() < 1e-9);
        let mut last = first;
        for k in 1..60_000u32 {
            last = safety.filter(
                SlaveCommand::Idle,
                push,
                &input(f64::from(k) * 1e-3, Vec3::zeros()),
                &mut ev,
            );
            ev.clear();
        }
        assert!((last.master.force_n.norm() - m.continuous_force_n).abs() < 0.02);
    }

    #[test]
    fn an_empty_or_invalid_configuration_is_refused() {
        let (s, m) = infos();
        let cfg = SafetyConfig {
            workspace_min_m: Some([0.5, 0.0, 0.0]),
            ..SafetyConfig::default()
        };
        assert!(matches!(
            Safety::new(&cfg, &s, &m),
            Err(SafetyError::EmptyBox { axis: 0, .. })
        ));
        let cfg = SafetyConfig {
            max_speed_mps: f64::NAN,
            ..SafetyConfig::default()
        };
        assert!(Safety::new(&cfg, &s, &m).is_err());
    }
}
