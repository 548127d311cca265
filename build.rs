//! Build script: IPOPT's C interface (bindgen, see `src/nlp/ipopt_ffi.rs`), MuJoCo
//! bindings (bindgen on the installed headers) and a small C shim that turns MuJoCo's
//! fatal errors into return codes (see `src/sim/mujoco_ffi.rs`).
//!
//! Where IPOPT is found, first match wins: `IPOPT_INCLUDE_DIR` (the directory that holds
//! `IpStdCInterface.h`) and `IPOPT_LIB_DIR` (the one that holds `libipopt.so`); else
//! Debian's `coinor-libipopt-dev`: `/usr/include/coin` and `/usr/lib`. Only `-lipopt` is
//! linked: the shared library carries its own dependencies (MUMPS, LAPACK, BLAS), whose
//! development links Debian does not install with it.
//!
//! Where MuJoCo is found, first match wins:
//! 1. `MUJOCO_INCLUDE_DIR` (the directory that holds `mujoco.h`) and `MUJOCO_LIB_DIR`
//!    (the directory that holds `libmujoco.so`);
//! 2. Debian's `libmujoco-dev`: `/usr/include/mujoco` and `/usr/lib/x86_64-linux-gnu`.
//!
//! Missing headers, library or libclang stop the build with the packages to install.

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

const DEFAULT_INCLUDE_DIR: &str = "/usr/include/mujoco";
const DEFAULT_LIB_DIR: &str = "/usr/lib/x86_64-linux-gnu";
const INSTALL_HINT: &str = "install MuJoCo's headers and library and libclang (Debian/Ubuntu: \
     `apt-get update && apt-get install -y libmujoco-dev libclang-dev`), or point \
     MUJOCO_INCLUDE_DIR at the directory with mujoco.h and MUJOCO_LIB_DIR at the one with libmujoco.so";

/// The error shim. MuJoCo calls `mju_user_error` on fatal errors and, if the handler
/// returns, carries on with a broken state (2.2.2 writes past its stack on "Stack
/// overflow"). Rust cannot `longjmp` and must not unwind through C, so the handler and
/// the `setjmp` points live here, in C: every guarded call sets a thread-local jump
/// target, the handler records the message and jumps back to it, and the call returns 1.
/// MuJoCo's own compiler handles engine errors the same way (setjmp/longjmp in C frames).
const SHIM_C: &str = r#"
#include <setjmp.h>
#include <string.h>
#include <mujoco/mujoco.h>

static _Thread_local jmp_buf* toparm_jump = NULL;
static _Thread_local char toparm_error[1024];
static _Thread_local unsigned long toparm_errors = 0;
static _Thread_local char toparm_warning[1024];
static _Thread_local unsigned long toparm_warnings = 0;

static void toparm_copy(char* dst, const char* msg) {
  strncpy(dst, msg ? msg : "(no message)", 1023);
  dst[1023] = 0;
}

/* Installed as mju_user_error: never returns into MuJoCo from a guarded call. */
void toparm_mj_error_handler(const char* msg) {
  toparm_copy(toparm_error, msg);
  toparm_errors++;
  if (toparm_jump) {
    jmp_buf* target = toparm_jump;
    toparm_jump = NULL;
    longjmp(*target, 1);
  }
  /* Outside a guarded call (only mj_loadXML, which reports through its buffer): return. */
}

/* Installed as mju_user_warning: warnings may return; the message is kept. */
void toparm_mj_warning_handler(const char* msg) {
  toparm_copy(toparm_warning, msg);
  toparm_warnings++;
}

const char* toparm_mj_last_error(void) { return toparm_error; }
unsigned long toparm_mj_error_count(void) { return toparm_errors; }
const char* toparm_mj_last_warning(void) { return toparm_warning; }
unsigned long toparm_mj_warning_count(void) { return toparm_warnings; }

#define TOPARM_GUARD(CALL)                        \
  do {                                            \
    jmp_buf target;                               \
    jmp_buf* saved = toparm_jump;                 \
    if (setjmp(target) != 0) {                    \
      toparm_jump = saved;                        \
      return 1;                                   \
    }                                             \
    toparm_jump = &target;                        \
    CALL;                                         \
    toparm_jump = saved;                          \
    return 0;                                     \
  } while (0)

int toparm_mj_make_data(const mjModel* m, mjData** out) { TOPARM_GUARD(*out = mj_makeData(m)); }
int toparm_mj_reset_data(const mjModel* m, mjData* d) { TOPARM_GUARD(mj_resetData(m, d)); }
int toparm_mj_step(const mjModel* m, mjData* d) { TOPARM_GUARD(mj_step(m, d)); }
int toparm_mj_forward(const mjModel* m, mjData* d) { TOPARM_GUARD(mj_forward(m, d)); }
int toparm_mj_kinematics_collision(const mjModel* m, mjData* d) {
  TOPARM_GUARD((mj_kinematics(m, d), mj_collision(m, d)));
}
"#;

fn env_dir(var: &str, default: &str) -> (PathBuf, bool) {
    println!("cargo:rerun-if-env-changed={var}");
    match env::var_os(var) {
        Some(v) if !v.is_empty() => (PathBuf::from(v), true),
        _ => (PathBuf::from(default), false),
    }
}

fn has_library(dir: &Path) -> bool {
    has_lib(dir, "mujoco") || dir.join("libmujoco.a").is_file()
}

const IPOPT_INCLUDE_DIR: &str = "/usr/include/coin";
const IPOPT_LIB_DIR: &str = "/usr/lib";
const IPOPT_HINT: &str = "install IPOPT's headers and library and libclang (Debian/Ubuntu: \
     `apt-get update && apt-get install -y coinor-libipopt-dev libclang-dev`), or point \
     IPOPT_INCLUDE_DIR at the directory with IpStdCInterface.h and IPOPT_LIB_DIR at the one with libipopt.so";

fn has_lib(dir: &Path, name: &str) -> bool {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten().any(|e| {
                let n = e.file_name();
                let n = n.to_string_lossy();
                n == format!("lib{name}.so") || n.starts_with(&format!("lib{name}.so."))
            })
        })
        .unwrap_or(false)
}

/// Bindgen on IPOPT's C interface and the link line for `libipopt`.
fn ipopt(out: &Path) {
    let (include, _) = env_dir("IPOPT_INCLUDE_DIR", IPOPT_INCLUDE_DIR);
    let (lib, overridden) = env_dir("IPOPT_LIB_DIR", IPOPT_LIB_DIR);
    let header = include.join("IpStdCInterface.h");
    if !header.is_file() {
        panic!("IPOPT header {} not found: {IPOPT_HINT}", header.display());
    }
    if !has_lib(&lib, "ipopt") {
        panic!(
            "IPOPT library libipopt.so not found in {}: {IPOPT_HINT}",
            lib.display()
        );
    }
    println!("cargo:rerun-if-changed={}", header.display());
    let builder = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{}", include.display()))
        .allowlist_function(
            "CreateIpoptProblem|FreeIpoptProblem|AddIpopt(Str|Num|Int)Option|IpoptSolve|SetIntermediateCallback",
        )
        .allowlist_type("ApplicationReturnStatus");
    generate(builder, &header, IPOPT_HINT, &out.join("ipopt_bindings.rs"));
    println!("cargo:rustc-link-search=native={}", lib.display());
    println!("cargo:rustc-link-lib=dylib=ipopt");
    if overridden {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    }
}

/// Runs `builder` (its header and allowlists set) with the options both bindings share,
/// and writes the result to `file`. A failure panics with `hint`, the package to install.
fn generate(builder: bindgen::Builder, header: &Path, hint: &str, file: &Path) {
    let builder = builder
        .prepend_enum_name(false)
        .layout_tests(false)
        .generate_comments(false)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()));
    // bindgen panics (rather than erring) when it cannot load libclang: name the package.
    let bindings =
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || builder.generate())) {
            Ok(Ok(b)) => b,
            Ok(Err(e)) => panic!("bindgen failed on {}: {e}: {hint}", header.display()),
            Err(_) => panic!("bindgen could not run (is libclang installed?): {hint}"),
        };
    bindings
        .write_to_file(file)
        .unwrap_or_else(|e| panic!("write {}: {e}", file.display()));
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    ipopt(&out);
    if env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return; // built without the MuJoCo engine
    }
    let (include, _) = env_dir("MUJOCO_INCLUDE_DIR", DEFAULT_INCLUDE_DIR);
    let (lib, lib_overridden) = env_dir("MUJOCO_LIB_DIR", DEFAULT_LIB_DIR);
    let header = include.join("mujoco.h");
    if !header.is_file() {
        panic!(
            "MuJoCo header {} not found: {INSTALL_HINT}",
            header.display()
        );
    }
    if !has_library(&lib) {
        panic!(
            "MuJoCo library libmujoco.so not found in {}: {INSTALL_HINT}",
            lib.display()
        );
    }
    println!("cargo:rerun-if-changed={}", header.display());
    // mujoco.h includes <mujoco/mjdata.h> etc., so the parent directory goes on the path too.
    let parent = include
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| include.clone());

    let builder = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{}", parent.display()))
        .clang_arg(format!("-I{}", include.display()))
        .allowlist_function(
            "mj_(loadXML|makeData|deleteData|deleteModel|step|forward|fullM|version|kinematics|collision|resetData|name2id|id2name|defaultVFS|makeEmptyFileVFS|deleteVFS)",
        )
        .allowlist_var("mju_user_.*")
        .allowlist_var("mjVERSION_HEADER")
        .allowlist_var("mjNWARNING|mjMAXVFS|mjMAXVFSNAME|mjNGAIN|mjNBIAS")
        .allowlist_type("mjModel|mjData|mjContact|mjVFS|mjtObj|mjtJoint|mjtIntegrator|mjtWarning|mjtGeom|mjtTrn|mjtDyn|mjtGain|mjtBias|mjtDisableBit");
    generate(
        builder,
        &header,
        INSTALL_HINT,
        &out.join("mujoco_bindings.rs"),
    );

    build_shim(&out, &parent, &include);

    println!("cargo:rustc-link-search=native={}", lib.display());
    println!("cargo:rustc-link-lib=dylib=mujoco");
    if lib_overridden {
        // A non-system location: let binaries and tests find the library at run time.
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    }
}

/// Compiles `SHIM_C` into `OUT_DIR/libtoparm_mujoco_shim.a` with the C compiler that
/// rustc links with on this platform (`CC`, else `cc`) and `AR` (else `ar`).
fn build_shim(out: &Path, parent: &Path, include: &Path) {
    println!("cargo:rerun-if-env-changed=CC");
    println!("cargo:rerun-if-env-changed=AR");
    let src = out.join("toparm_mujoco_shim.c");
    let obj = out.join("toparm_mujoco_shim.o");
    let lib = out.join("libtoparm_mujoco_shim.a");
    std::fs::write(&src, SHIM_C).expect("write the C shim to OUT_DIR");
    let cc = env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Command::new(&cc)
        .args(["-std=c11", "-O2", "-fPIC", "-Wall", "-Wextra", "-c"])
        .arg(format!("-I{}", parent.display()))
        .arg(format!("-I{}", include.display()))
        .arg(&src)
        .arg("-o")
        .arg(&obj)
        .status()
        .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}` for the MuJoCo shim: {e} (Debian: apt-get install -y gcc)"));
    if !status.success() {
        panic!(
            "`{cc}` failed to compile the MuJoCo shim {}: {status}",
            src.display()
        );
    }
    let _ = std::fs::remove_file(&lib);
    let ar = env::var("AR").unwrap_or_else(|_| "ar".into());
    let status = Command::new(&ar)
        .arg("crs")
        .arg(&lib)
        .arg(&obj)
        .status()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run `{ar}` for the MuJoCo shim: {e} (Debian: apt-get install -y binutils)"
            )
        });
    if !status.success() {
        panic!("`{ar}` failed to archive the MuJoCo shim: {status}");
    }
    println!("cargo:rustc-link-search=native={}", out.display());
    println!("cargo:rustc-link-lib=static=toparm_mujoco_shim");
}
