//! What the two FFI modules (`nlp::ipopt_ffi`, `sim::mujoco_ffi`) share. Safe code only:
//! the crate denies `unsafe` everywhere else, so this file holds macros, which expand
//! inside the FFI module that calls them (and under that module's `allow(unsafe_code)`).

/// Declares `pub mod sys` holding the bindgen output `$file` that `build.rs` wrote to
/// `OUT_DIR`, with the lints that C's names and the unused bindings would raise allowed.
macro_rules! bindgen_sys {
    ($(#[$attr:meta])* $file:literal) => {
        $(#[$attr])*
        #[allow(
            non_snake_case,
            non_camel_case_types,
            non_upper_case_globals,
            dead_code,
            clippy::all
        )]
        pub mod sys {
            include!(concat!(env!("OUT_DIR"), "/", $file));
        }
    };
}

pub(crate) use bindgen_sys;
