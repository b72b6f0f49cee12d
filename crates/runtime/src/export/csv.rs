//! A take to the demonstration CSV (docs/method.md, "Demonstration CSV"): a header row `t,x,y,z`
//! (or the signal's own columns), `t` in seconds from the take's first frame, strictly
//! increasing, then one column per degree of freedom in SI units. Floats are written in Rust's
//! shortest round-trip form, so parsing them gives back the recorded bits.

use super::ExportError;
use crate::log::Frame;
use reprise_hal::SlaveCommand;
use std::io::Write;
use std::str::FromStr;

/// Which recorded signal to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Signal {
    /// Slave tip position, m (the default: what the task was done with).
    #[default]
    SlavePosition,
    /// Slave tip velocity, m/s.
    SlaveVelocity,
    /// Slave impedance setpoint sent, m (ticks with an idle command are left out).
    SlaveSetpoint,
    /// Force applied by the slave's motors, N.
    SlaveAppliedForce,
    /// Contact force on the slave, N.
    SlaveContactForce,
    /// Master stylus position, m (master base frame).
    MasterPosition,
    /// Master stylus velocity, m/s.
    MasterVelocity,
    /// Force rendered by the master, N.
    MasterForce,
    /// The probe's four aux values.
    Aux,
}

impl Signal {
    /// Every signal, in the order of [`Signal::NAMES`].
    pub const ALL: [Signal; 9] = [
        Signal::SlavePosition,
        Signal::SlaveVelocity,
        Signal::SlaveSetpoint,
        Signal::SlaveAppliedForce,
        Signal::SlaveContactForce,
        Signal::MasterPosition,
        Signal::MasterVelocity,
        Signal::MasterForce,
        Signal::Aux,
    ];
    /// The names accepted by [`Signal::from_str`].
    pub const NAMES: [&'static str; 9] = [
        "slave-position",
        "slave-velocity",
        "slave-setpoint",
        "slave-applied-force",
        "slave-contact-force",
        "master-position",
        "master-velocity",
        "master-force",
        "aux",
    ];

    /// The signal's name.
    pub fn as_str(self) -> &'static str {
        let i = Self::ALL.iter().position(|s| *s == self).unwrap_or(0);
        Self::NAMES.get(i).copied().unwrap_or("slave-position")
    }

    /// The CSV header row (without the newline).
    pub fn header(self) -> &'static str {
        match self {
            Signal::Aux => "t,a0,a1,a2,a3",
            _ => "t,x,y,z",
        }
    }

    /// The signal's values at `f`; `None` when the frame has none (idle setpoint).
    pub fn values(self, f: &Frame) -> Option<([f64; 4], usize)> {
        let v3 = |v: &reprise_hal::Vec3| Some(([v.x, v.y, v.z, 0.0], 3));
        match self {
            Signal::SlavePosition => v3(&f.slave.position_m),
            Signal::SlaveVelocity => v3(&f.slave.velocity_mps),
            Signal::SlaveSetpoint => match &f.slave_cmd {
                SlaveCommand::Impedance(c) => v3(&c.position_m),
                SlaveCommand::Idle => None,
            },
            Signal::SlaveAppliedForce => v3(&f.slave.applied_force_n),
            Signal::SlaveContactForce => v3(&f.slave.contact_force_n),
            Signal::MasterPosition => v3(&f.master.position_m),
            Signal::MasterVelocity => v3(&f.master.velocity_mps),
            Signal::MasterForce => v3(&f.master_cmd.force_n),
            Signal::Aux => Some((f.aux, 4)),
        }
    }
}

impl FromStr for Signal {
    type Err = ExportError;
    fn from_str(s: &str) -> Result<Self, ExportError> {
        Self::NAMES
            .iter()
            .position(|n| *n == s)
            .and_then(|i| Self::ALL.get(i).copied())
            .ok_or_else(|| ExportError::UnknownSignal(s.to_owned()))
    }
}

/// What an export wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CsvReport {
    /// Data rows written.
    pub rows: usize,
    /// Frames left out because they had no value for the signal.
    pub skipped: usize,
}

/// Write the frames of take `take_index` (`frames` = that take's frames, in order) as CSV.
pub fn write_take_csv<W: Write>(
    frames: &[Frame],
    take_index: usize,
    signal: Signal,
    out: W,
) -> Result<CsvReport, ExportError> {
    let mut out = std::io::BufWriter::new(out);
    let t0 = frames.first().map(|f| f.time_ns).unwrap_or(0);
    writeln!(out, "{}", signal.header())?;
    let (mut rows, mut skipped) = (0usize, 0usize);
    let mut last_ns: Option<u64> = None;
    for f in frames {
        let Some((v, n)) = signal.values(f) else {
            skipped += 1;
            continue;
        };
        if last_ns.is_some_and(|l| f.time_ns <= l) {
            return Err(ExportError::NonMonotone(f.tick));
        }
        last_ns = Some(f.time_ns);
        let t_s = f.time_ns.saturating_sub(t0) as f64 * 1e-9;
        write!(out, "{t_s}")?;
        for x in v.iter().take(n) {
            write!(out, ",{x}")?;
        }
        writeln!(out)?;
        rows += 1;
    }
    if rows == 0 {
        return Err(ExportError::Empty(take_index, signal.as_str()));
    }
    out.flush()?;
    Ok(CsvReport { rows, skipped })
}
