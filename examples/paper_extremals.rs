//! The paper's four time-optimal motions of the planar 2-link arm (|u1| <= 25 N m,
//! |u2| <= 9 N m), solved by the minimum principle: for each printed example, its arc
//! structure is shot from the built-in anchor to the paper's goal and the extremal's
//! certificate is checked.
//!
//! Run with `cargo run --release --example paper_extremals`.

use toparm::base::model::ArmSpec;
use toparm::plan::common::structure::{paper_structures, Goal};
use toparm::plan::indirect::{paper, pmp};

fn main() -> toparm::Result<()> {
    let chain = ArmSpec::geering().chain::<2>()?;
    let structures = paper_structures();
    println!("type  goal (phi_b, psi_b) rad   T (s)         paper T (s)  certified");
    for ex in paper::examples() {
        let s = &structures[(ex.kind - 1) as usize].1;
        let goal = Goal {
            phi_b: ex.phi_b,
            psi_b: ex.psi_b,
        };
        let e = pmp::solve_structure(&chain, &goal, s, &pmp::Options::default())?;
        println!(
            "{}     ({:+.4}, {:+.4})        {:.9}   {:<11}  {}",
            ex.kind, ex.phi_b, ex.psi_b, e.t_final, ex.t_final, e.certificate.optimal
        );
        // The extremal must satisfy the minimum principle along the whole motion: H = 0,
        // the switching functions vanish at the switches, the controls follow their signs.
        assert!(
            e.certificate.optimal,
            "type {}: {:?}",
            ex.kind, e.certificate
        );
    }
    Ok(())
}

#[test]
fn the_paper_extremals_are_certified() {
    main().unwrap();
}
