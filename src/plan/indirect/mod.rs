//! The indirect method (the minimum principle): [`extremal`], its solutions for any
//! chain; [`pmp`], shooting for the 2-link arm with
//! the paper's closed form; [`adjoint`], costates and the certificate of a bang-bang
//! schedule for a chain of any number of links; [`switching`], an independent
//! switching-time optimisation; [`map`], the global optimum over the target angle;
//! [`rigid`], the rigid-arm motion (psi held at 0), the singular limit of type 1;
//! [`paper`], the paper's printed examples.

pub mod adjoint;
pub mod extremal;
pub mod map;
pub mod paper;
pub mod pmp;
pub mod rigid;
pub mod switching;
