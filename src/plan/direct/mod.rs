//! Direct transcription and what builds on it: [`transcription`], multiple shooting
//! solved by IPOPT; [`mesh`], refinement until T settles; [`structure`], the arcs and
//! contacts read off a solution; [`exact`], the exact solve of a bang-bang structure with
//! touch points and joint-limit arcs; [`optimal`], the optimiser that composes them
//! (seeds -> coarse solves -> refinement -> exact structure -> check).

pub mod exact;
pub mod mesh;
pub mod optimal;
pub mod structure;
pub mod transcription;

pub use mesh::*;
pub use transcription::*;
