//! The refining planners (every `global` and `optimal` scenario of the suite) on rayon
//! pools of 1, 8 and 32 threads, the scenarios planned side by side as `toparm suite` plans
//! them: every pass finishes within its bound, and every plan is bit for bit the one made
//! at 1 thread, also while two threads of this process burn CPU beside them.
//!
//! Before the IPOPT solves moved to their own thread (src/nlp/ipopt_ffi.rs), a worker that
//! held the solver lock took another scenario's job while it waited in a callback's
//! parallel loop, and that job waited for the lock its own thread held: `toparm suite`
//! hung in 3 of 6 runs at 8 threads. This test, on that code, hung at its first 8-thread
//! pass and failed at the bound.

use rayon::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use toparm::scenario::Scenario;

/// Everything a plan decides: T to the bit, the torque schedule, the refinement's
/// structure and mesh, or the error.
fn fingerprint(s: &Scenario) -> String {
    match toparm::pipeline::plan(s) {
        Ok(p) => format!(
            "T {:016x} structure {:?} intervals {:?} refinement error {:?} schedule {:?}",
            p.t_final.to_bits(),
            p.refinement().map(|r| &r.structure),
            p.refinement().map(|r| r.intervals),
            p.refinement_error(),
            p.schedule
        ),
        Err(e) => format!("error {e}"),
    }
}

fn refining_scenarios() -> Vec<Scenario> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let paths = toparm::scenario::collect(&[dir]).expect("scenarios/");
    let all = toparm::scenario::load_all(&paths).expect("the suite loads");
    let refining: Vec<Scenario> = all
        .into_iter()
        .filter(|s| matches!(s.planner().kind(), "global" | "optimal"))
        .collect();
    assert!(
        refining.len() >= 10,
        "only {} refining scenarios",
        refining.len()
    );
    refining
}

/// One pass: every scenario planned in parallel on a pool of `threads`, in a thread of
/// its own so that a hang fails the test at `bound` instead of hanging it.
fn pass(scenarios: &[Scenario], threads: usize, bound: Duration) -> Vec<(String, String)> {
    let (tx, rx) = mpsc::channel();
    let owned = scenarios.to_vec();
    std::thread::spawn(move || {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        let out: Vec<(String, String)> = pool.install(|| {
            owned
                .par_iter()
                .map(|s| (s.name().to_string(), fingerprint(s)))
                .collect()
        });
        let _ = tx.send(out);
    });
    rx.recv_timeout(bound).unwrap_or_else(|_| {
        panic!(
            "planning {} scenarios on {threads} threads did not finish in {bound:?}: a hang",
            scenarios.len()
        )
    })
}

/// Two threads that spin until the value is dropped: CPU time of this process that does
/// no planning (Ipopt 3.11's `max_cpu_time` counted it against every solve).
struct Hog(Arc<AtomicBool>);

impl Hog {
    fn start() -> Hog {
        let stop = Arc::new(AtomicBool::new(false));
        for _ in 0..2 {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            });
        }
        Hog(stop)
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

#[test]
fn refining_plans_finish_and_agree_at_1_8_and_32_threads() {
    let scenarios = refining_scenarios();
    // A pass on more threads does the same work on the same cores as the sequential one,
    // so each is bounded by 3 times the sequential pass (+ 60 s): a loaded machine slows
    // both alike, and a hang cannot pass. The sequential pass itself gets 30 minutes.
    let started = Instant::now();
    let reference = pass(&scenarios, 1, Duration::from_secs(1800));
    let sequential = started.elapsed();
    eprintln!("1 thread: {sequential:.1?}");
    let bound = 3 * sequential + Duration::from_secs(60);
    for (threads, hog) in [(8, false), (32, false), (8, true), (32, true)] {
        let _hog = hog.then(Hog::start);
        let started = Instant::now();
        let got = pass(&scenarios, threads, bound);
        eprintln!(
            "{threads} threads, CPU hog {hog}: {:.1?}",
            started.elapsed()
        );
        for ((name, want), (name2, have)) in reference.iter().zip(&got) {
            assert_eq!(name, name2);
            assert_eq!(
                want, have,
                "{name}: the plan at {threads} threads (CPU hog: {hog}) differs from the one \
                 at 1 thread"
            );
        }
    }
}
