//! A minute of simulated teleoperation at 1 kHz: the operator performs takes through the master,
//! the slave follows `map(master)`, and the takes are scored. Prints the CPU time it took and the
//! score of every take, over a few seeds.
//!
//! `cargo run --release -p reprise-sim --example minute [seeds]`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use reprise_hal::{
    Device, ImpedanceCommand, Master, MasterToSlave, Slave, SlaveCommand, Vec3, VirtualTime,
};
use reprise_sim::*;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let world = WorldConfig::default();
    let (mut full, mut total, mut cpu_s) = (0, 0, 0.0);
    for seed in 0..seeds {
        let vt = VirtualTime::new();
        let mut slave = SimSlave::new(SimSlaveConfig::default(), world, vt.shared())?;
        let script: Vec<Action> = (0..6)
            .map(|i| {
                Action::Take(TakeSpec {
                    start_hole: (i + seed as usize) % 4,
                    cycles: 1,
                    ..TakeSpec::default()
                })
            })
            .collect();
        let op = SimOperator::new(OperatorConfig::default(), world, slave.view(), script, seed);
        let truth = op.truth();
        let mut master =
            SimMaster::new(SimMasterConfig::default(), vt.shared())?.with_driver(Box::new(op));
        master.start()?;
        slave.start()?;
        let map = MasterToSlave::default();
        let info = slave.info().clone();
        let mut t = Vec::with_capacity(60_000);
        let mut p = Vec::with_capacity(60_000);
        let mut cuts = Vec::new();
        let mut was = false;
        let start = Instant::now();
        for tick in 0..60_000u64 {
            vt.advance_by(1_000_000);
            let m = master.read()?;
            let s = slave.read()?;
            let sp = map
                .map_position(&m.position_m)
                .sup(&info.workspace_min_m)
                .inf(&info.workspace_max_m);
            slave.command(&SlaveCommand::Impedance(ImpedanceCommand::hold(
                sp,
                Vec3::repeat(800.0),
                Vec3::repeat(8.0),
            )))?;
            if m.buttons.primary() && !was {
                cuts.push(t.len());
            }
            was = m.buttons.primary();
            t.push(tick as f64 * 1e-3);
            p.push(s.position_m);
        }
        let elapsed = start.elapsed().as_secs_f64();
        cpu_s += elapsed;
        let mut line = String::new();
        for w in cuts.chunks(2) {
            if let [a, b] = w {
                let sc = score_trajectory(&t[*a..*b], &p[*a..*b], &world, &ScoreConfig::default())?;
                total += 1;
                if sc.holes_per_cycle == vec![4] {
                    full += 1;
                }
                line.push_str(&format!(
                    " {:?}/{:.1}s/{:.2}mm",
                    sc.holes_per_cycle,
                    t[*b] - t[*a],
                    1e3 * sc.smallest_entry_margin_m.unwrap_or(f64::NAN)
                ));
            }
        }
        println!(
            "seed {seed}: 60 s simulated in {:.3} s; takes started {}:{line}",
            elapsed,
            truth.takes_started()
        );
    }
    println!(
        "mean {:.3} s per simulated minute; {full}/{total} takes entered all four holes",
        cpu_s / seeds as f64
    );
    Ok(())
}
