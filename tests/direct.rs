//! The direct transcription (multiple shooting + IPOPT) against the certified optima.

use std::f64::consts::TAU;
use toparm::model::ArmSpec;
use toparm::path::Line;
use toparm::plan::direct::{self, DirectOptions, Mesh, Problem, State, Trajectory};
use toparm::plan::phase::{self, PhaseOptions};

#[test]
#[ignore]
fn experiment_type3_free() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let radii = [0.02, 0.02];
    let goal = [0.76, -TAU];
    let p = Problem {
        chain: &chain,
        radii: &radii,
        obstacles: &[],
        margin: 0.01,
        start: State::rest([0.0, 0.0]),
        goal: State::rest(goal),
    };
    let line = Line::new([0.0, 0.0], goal).unwrap();
    let ps = phase::solve(&chain, &line, &PhaseOptions::default()).unwrap();
    let seed = Trajectory::from_phase(&chain, &line, &ps);
    for k in [20, 40, 80, 160, 400] {
        let mesh = Mesh::uniform(k, seed.duration(), 2e-3);
        let t0 = std::time::Instant::now();
        match direct::solve(&p, &mesh, &seed, &DirectOptions::default()) {
            Ok(s) => println!(
                "K {k}: T {:.9} iters {} kkt {:.2e} viol {:.2e} in {:.3} s",
                s.t_final,
                s.nlp.iterations,
                s.nlp.kkt_residual,
                s.nlp.max_violation,
                t0.elapsed().as_secs_f64()
            ),
            Err(e) => println!("K {k}: {e} in {:.3} s", t0.elapsed().as_secs_f64()),
        }
    }
}

#[test]
#[ignore]
fn experiment_type3_refine() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let radii = [0.02, 0.02];
    let goal = [0.76, -TAU];
    let p = Problem {
        chain: &chain,
        radii: &radii,
        obstacles: &[],
        margin: 0.01,
        start: State::rest([0.0, 0.0]),
        goal: State::rest(goal),
    };
    let line = Line::new([0.0, 0.0], goal).unwrap();
    let ps = phase::solve(&chain, &line, &PhaseOptions::default()).unwrap();
    let seed = Trajectory::from_phase(&chain, &line, &ps);
    let t0 = std::time::Instant::now();
    let r = direct::refine(&p, &seed, &direct::RefineOptions::default()).unwrap();
    println!(
        "rounds {:?} change {:e} in {:.3} s",
        r.rounds,
        r.change,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "T {:.10} err {:e}",
        r.solution.t_final,
        r.solution.t_final / 0.9756444 - 1.0
    );
}

#[test]
#[ignore]
fn experiment_around() {
    use toparm::geometry::Obstacle;
    use toparm::plan::global::{self, GlobalOptions, World};
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>().unwrap();
    let radii = spec.radii();
    let obs = vec![Obstacle::Circle {
        center_m: [0.44, 0.25],
        radius_m: 0.04,
    }];
    let goal = [0.979, 0.0];
    let world = World {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
    };
    let opts = GlobalOptions {
        margin: 0.01,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let g = global::plan(&world, [0.0, 0.0], goal, &opts, &|_| {}).unwrap();
    println!(
        "search T {:.6} in {:.3} s",
        g.solution.t_final,
        t0.elapsed().as_secs_f64()
    );
    let seed = Trajectory::from_phase(&chain, &g.path, &g.solution);
    for buffer in [0.0, 1e-3] {
        let p = Problem {
            chain: &chain,
            radii: &radii,
            obstacles: &obs,
            margin: 0.01 + buffer,
            start: State::rest([0.0, 0.0]),
            goal: State::rest(goal),
        };
        let t0 = std::time::Instant::now();
        match direct::refine(&p, &seed, &direct::RefineOptions::default()) {
            Ok(r) => {
                println!(
                    "buffer {buffer}: rounds {:?} change {:e} in {:.3} s",
                    r.rounds,
                    r.change,
                    t0.elapsed().as_secs_f64()
                );
                let s = &r.solution;
                println!(
                    "T {:.10} kkt {:e} viol {:e}",
                    s.t_final, s.nlp.kkt_residual, s.nlp.max_violation
                );
                let act: Vec<_> = s
                    .samples
                    .iter()
                    .filter(|c| c.multiplier > 1e-4)
                    .map(|c| (c.t, c.link, c.clearance, c.multiplier))
                    .collect();
                println!("active {:?}", &act[..act.len().min(20)]);
                let st = toparm::plan::exact::extract(s, p.margin);
                println!(
                    "structure {} switches {:?} contacts {:?}",
                    st.describe(),
                    st.joints
                        .iter()
                        .map(|j| j.switches.clone())
                        .collect::<Vec<_>>(),
                    st.contacts
                );
                let t1 = std::time::Instant::now();
                match toparm::plan::exact::solve_touches(&chain, &radii, &obs, p.margin, p.start, p.goal, &st.joints, &st.contacts, s.t_final) {
                    Ok(e) => println!("exact T {:.12} switches {:?} touches {:?} clear {:?} mult {:?} kkt {:e} viol {:e} iters {} in {:.3} s", e.t_final, e.switches, e.touch_times, e.touch_clearance, e.touch_multipliers, e.nlp.kkt_residual, e.nlp.max_violation, e.nlp.iterations, t1.elapsed().as_secs_f64()),
                    Err(e) => println!("exact: {e}"),
                }
                let sat: Vec<String> = s
                    .scaled
                    .iter()
                    .zip(s.times())
                    .filter(|(v, _)| v.iter().any(|x| x.abs() < 1.0 - 1e-6))
                    .map(|(v, t)| format!("{t:.5}:{:+.6}/{:+.6}", v[0], v[1]))
                    .collect();
                println!("controls {}", sat.join(" "));
            }
            Err(e) => println!("buffer {buffer}: {e}"),
        }
        let mesh = Mesh::uniform(400, seed.duration(), 2e-3);
        let t0 = std::time::Instant::now();
        match direct::solve(&p, &mesh, &seed, &DirectOptions::default()) {
            Ok(s) => {
                println!(
                    "N400 T {:.10} iters {} in {:.3} s",
                    s.t_final,
                    s.nlp.iterations,
                    t0.elapsed().as_secs_f64()
                );
                let act: Vec<_> = s
                    .samples
                    .iter()
                    .filter(|c| c.multiplier > 1e-8)
                    .map(|c| (c.t, c.link, c.clearance, c.multiplier))
                    .collect();
                println!("N400 active {:?}", &act[..act.len().min(20)]);
            }
            Err(e) => println!("N400: {e}"),
        }
    }
}
