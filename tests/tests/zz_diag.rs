#![allow(clippy::unwrap_used, clippy::expect_used)]
use reprise::experiment::{self, ExperimentOptions};
use reprise::session;
use reprise_learn::{learn, Method, RolloutLength};
use reprise_sim::CyclePath;

#[test]
fn diag() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ExperimentOptions { takes: 2, ..ExperimentOptions::default() };
    let c = experiment::cell(&opts, 1, 0);
    let rec = session::record_takes(&c, experiment::script(1, 2), &dir.path().join("r.rlog")).unwrap();
    for t in &rec.takes {
        let d = &t.demo;
        for k in 0..3 { let col=&d.columns[k]; println!("take {} axis {k}: min {:.4} max {:.4} first {:.4}", t.index, col.iter().cloned().fold(f64::INFINITY,f64::min), col.iter().cloned().fold(f64::NEG_INFINITY,f64::max), col[0]); }
    }
    let demos: Vec<_> = rec.takes.iter().map(|t| t.demo.clone()).collect();
    let l = learn(&demos, &experiment::learn_options(Method::EmDmp, 1), &mut |_| {}).unwrap();
    let start = CyclePath::new(c.world, c.operator.cycle).position_at(0.0);
    println!("start {:?} ref start {:?}", start, l.skill.reference_start);
    let tr = l.skill.rollout(Some(&[start.x, start.y, start.z]), RolloutLength::Cycles(1.0), 10.0).unwrap();
    for (i, x) in tr.x.iter().enumerate().step_by(5) { println!("rollout t {:.1} {:?} ph {:.2}", tr.t_s[i], x, tr.phase[i]); }
    let run = session::run_skill(&c, &l.skill, start, 1, &dir.path().join("s.rlog")).unwrap();
    println!("run start {:?} completed {} final {:?} n {}", run.start_m, run.completed, run.final_mode, run.t_s.len());
    for i in (0..run.t_s.len()).step_by(500) { println!("run t {:.2} {:?} {:?}", run.t_s[i], run.position_m[i], run.mode[i]); }
}
