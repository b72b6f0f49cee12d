//! Shared by the supervisor, safety and bumpless tests: a synthetic plant that closes the loop
//! around the supervisor without devices, and a small deterministic random generator.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{Buttons, DeviceInfo, MasterState, SlaveCommand, SlaveState, Vec3};
use reprise_runtime::executor::Circle;
use reprise_runtime::supervisor::Supervisor;
use reprise_runtime::{Config, Event, Events, Mode, TickHandler, TickInput, TickOutput};

/// SplitMix64: deterministic, seedable, good enough for test scenarios.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}

/// The slave as a point mass under the commanded impedance (closed at the tick rate), resting on
/// a plate (a stiff floor) at `floor_y_m`; the master moved kinematically by the test.
pub struct Plant {
    pub tick: u64,
    pub dt_s: f64,
    pub slave: SlaveState,
    pub master: MasterState,
    pub mass_kg: f64,
    pub floor_y_m: f64,
    pub master_fresh: bool,
    pub slave_fresh: bool,
}

impl Plant {
    pub fn new(slave_p: Vec3, master_p: Vec3) -> Self {
        Self {
            tick: 0,
            dt_s: 1e-3,
            slave: SlaveState {
                position_m: slave_p,
                ..SlaveState::default()
            },
            master: MasterState {
                position_m: master_p,
                ..MasterState::default()
            },
            mass_kg: 0.15,
            floor_y_m: -0.05,
            master_fresh: true,
            slave_fresh: true,
        }
    }

    /// The input of this tick; both devices' samples are stamped with the tick (they advance).
    pub fn input(&self) -> TickInput {
        let stamp = reprise_hal::Stamp {
            device_time_ns: (self.tick as f64 * self.dt_s * 1e9) as u64 + 1,
            seq: self.tick + 1,
        };
        let (mut master, mut slave) = (self.master, self.slave);
        master.stamp = stamp;
        slave.stamp = stamp;
        TickInput {
            tick: self.tick,
            t_s: self.tick as f64 * self.dt_s,
            dt_s: self.dt_s,
            master,
            slave,
            master_fresh: self.master_fresh,
            slave_fresh: self.slave_fresh,
        }
    }

    /// Apply `out` to the slave for one period (10 sub-steps), advance time.
    pub fn apply(&mut self, out: &TickOutput) {
        let h = self.dt_s / 10.0;
        for _ in 0..10 {
            let s = &mut self.slave;
            let mut f = match out.slave {
                SlaveCommand::Impedance(c) => {
                    let f = c.force_at(&s.position_m, &s.velocity_mps);
                    let n = f.norm();
                    if n > 8.5 {
                        f * (8.5 / n)
                    } else {
                        f
                    }
                }
                SlaveCommand::Idle => Vec3::zeros(),
            };
            let pen = self.floor_y_m - s.position_m.y;
            let contact = if pen > 0.0 {
                Vec3::new(0.0, 20_000.0 * pen - 40.0 * s.velocity_mps.y.min(0.0), 0.0)
            } else {
                Vec3::zeros()
            };
            f += contact;
            s.contact_force_n = contact;
            s.velocity_mps += f * (h / self.mass_kg);
            s.position_m += s.velocity_mps * h;
        }
        self.master.force_n = out.master.force_n;
        self.tick += 1;
    }

    /// Move the master to `p` this tick (velocity by finite difference).
    pub fn move_master_to(&mut self, p: Vec3) {
        self.master.velocity_mps = (p - self.master.position_m) / self.dt_s;
        self.master.position_m = p;
    }

    pub fn set_buttons(&mut self, b: u8) {
        self.master.buttons = Buttons(b);
    }
}

pub fn infos() -> (DeviceInfo, DeviceInfo) {
    (
        DeviceInfo::phantom_omni("omni", "test"),
        DeviceInfo::phantom_premium_15a("premium", "test"),
    )
}

/// A supervisor with the default configuration and a circle skill about `centre`.
pub fn supervisor_with_circle(
    cfg: &Config,
    centre: Vec3,
    radius_m: f64,
    period_s: f64,
) -> Supervisor {
    let (m, s) = infos();
    Supervisor::new(cfg.sections(), &m, &s)
        .unwrap()
        .with_skill(Box::new(Circle::horizontal(centre, radius_m, period_s)))
        .unwrap()
}

/// One tick: supervisor, then plant. Returns the output and the events.
pub fn step(sup: &mut Supervisor, plant: &mut Plant) -> (TickOutput, Events) {
    let mut ev = Events::default();
    let out = sup.tick(&plant.input(), &mut ev);
    plant.apply(&out);
    (out, ev)
}

pub fn setpoint(out: &TickOutput) -> Option<(Vec3, Vec3)> {
    match out.slave {
        SlaveCommand::Impedance(c) => Some((c.position_m, c.velocity_mps)),
        SlaveCommand::Idle => None,
    }
}

pub fn mode_changes(ev: &Events) -> impl Iterator<Item = (Mode, Mode)> + '_ {
    ev.iter().filter_map(|e| match e {
        Event::ModeChanged { from, to, .. } => Some((*from, *to)),
        _ => None,
    })
}

/// Tick with the master still until the mode is `mode` (at most `max` ticks).
pub fn run_until(sup: &mut Supervisor, plant: &mut Plant, mode: Mode, max: u32) -> bool {
    for _ in 0..max {
        plant.master.velocity_mps = Vec3::zeros();
        let (out, _) = step(sup, plant);
        if out.mode == mode {
            return true;
        }
    }
    false
}

/// The loop of a fake master and slave (slave at (0, −0.03, 0)) on virtual time with the default
/// supervisor, run 500 ticks into teleoperation; with the supervisor's command sender.
pub fn fake_cell_in_teleop() -> (
    reprise_runtime::ControlLoop<
        reprise_runtime::fake::FakeMaster,
        reprise_runtime::fake::FakeSlave,
        Supervisor,
    >,
    reprise_runtime::supervisor::CommandSender,
) {
    let time = reprise_hal::VirtualTime::new();
    let (m, mut s) = reprise_runtime::fake::fake_pair_on(&time);
    s.set_position(Vec3::new(0.0, -0.03, 0.0));
    let cfg = Config::default();
    let sup = Supervisor::new(
        cfg.sections(),
        &DeviceInfo::phantom_omni("m", "fake"),
        &DeviceInfo::phantom_premium_15a("s", "fake"),
    )
    .unwrap();
    let sender = sup.command_sender();
    let mut lp = reprise_runtime::ControlLoop::new(
        m,
        s,
        sup,
        Box::new(reprise_runtime::VirtualClock::with_time(time)),
        cfg.control_loop.clone(),
    );
    lp.run(reprise_runtime::RunLimit::ticks(500));
    let engaged = lp.handler().mode();
    assert!(
        matches!(engaged, Mode::TeleopEngaged | Mode::TeleopAligning),
        "{engaged:?}"
    );
    (lp, sender)
}
