//! The checked-in header equals a fresh cbindgen generation, and compiles as C99.
//!
//! The C functions of both number formats are declared by one macro
//! (`src/abi.rs`, `tracker_abi!`), which cbindgen cannot see through in the
//! source: the header is generated from the crate as rustc expands it
//! (`cargo rustc -- -Zunpretty=expanded`, allowed on a stable toolchain by
//! RUSTC_BOOTSTRAP=1 for this one command, in its own target directory
//! `target/header-expand` so that it never waits on the test's own build).
//!
//! Regenerate after changing the ABI: `RESOTRACK_BLESS=1 cargo test -p resotrack-ffi --test header`.

use std::path::PathBuf;
use std::process::Command;

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The crate's source with its macros expanded (what cbindgen reads).
fn expanded() -> PathBuf {
    let dir = crate_dir();
    let target = dir.join("../../target/header-expand");
    let out = Command::new(env!("CARGO"))
        .args(["rustc", "--quiet", "--lib", "--profile=check", "--manifest-path"])
        .arg(dir.join("Cargo.toml"))
        .args(["--", "-Zunpretty=expanded"])
        .env("RUSTC_BOOTSTRAP", "1")
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .expect("cargo rustc runs");
    assert!(
        out.status.success() && !out.stdout.is_empty(),
        "cargo rustc -Zunpretty=expanded failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::create_dir_all(&target).unwrap();
    let path = target.join(format!("resotrack-ffi-expanded-{}.rs", std::process::id()));
    std::fs::write(&path, out.stdout).unwrap();
    path
}

fn generate() -> String {
    let dir = crate_dir();
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let src = expanded();
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(&src) // every module inline: one declaration each
        .generate()
        .expect("cbindgen generates the header")
        .write(&mut out);
    let _ = std::fs::remove_file(&src);
    String::from_utf8(out).expect("utf-8 header")
}

#[test]
fn header_is_fresh() {
    let path = crate_dir().join("include/resotrack.h");
    let fresh = generate();
    if std::env::var_os("RESOTRACK_BLESS").is_some() {
        std::fs::write(&path, &fresh).unwrap();
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        checked_in == fresh,
        "include/resotrack.h is stale (an ABI item or its doc comment changed): regenerate it with \
         RESOTRACK_BLESS=1 cargo test -p resotrack-ffi --test header, and commit it (CONTRIBUTING.md, 'A C ABI field')"
    );
}

#[test]
fn header_compiles_as_c99() {
    // Every declaration used once, with sizeof and the constants.
    let body = "#include \"resotrack.h\"\n\
         static resotrack_tracker t;\n\
         int main(void) {\n\
           double th[6] = {0}; double xr = 0.0; resotrack_settings s;\n\
           int c = resotrack_tracker_init_preset(&t, \"robust\", 1.6e-5, 72788.7, th, 0.5, 4.0);\n\
           c |= resotrack_settings_from_preset(\"robust\", &s);\n\
           c |= resotrack_tracker_init(&t, &s, 1.6e-5, 72788.7, th, 0.5, 4.0);\n\
           c |= resotrack_tracker_step(&t, 0.0, 0.0, &xr);\n\
           (void)resotrack_error_message(c); (void)resotrack_tracker_error_field(&t);\n\
           return (int)(sizeof t + resotrack_tracker_size() + resotrack_tracker_align()\n\
             + (size_t)resotrack_tracker_omega_ref(&t) + (size_t)resotrack_tracker_damping(&t)) & RESOTRACK_STEP_READOUT;\n\
         }\n";
    for std_flag in ["-std=c99", "-std=c11"] {
        let Some(r) = compile_c("use", body, std_flag, &[]) else {
            return;
        };
        if let Err(e) = r {
            panic!("gcc {std_flag} failed:\n{e}");
        }
    }
}

/// Compiles `body` against the header under `std_flag` (e.g. "-std=c99"), warnings as
/// errors; Ok, or gcc's message. None: no C compiler.
fn compile_c(name: &str, body: &str, std_flag: &str, defines: &[&str]) -> Option<Result<(), String>> {
    let gcc = std::env::var("CC").unwrap_or_else(|_| "gcc".into());
    if Command::new(&gcc).arg("--version").output().is_err() {
        eprintln!("skipped: no C compiler ({gcc})");
        return None;
    }
    let tmp = std::env::temp_dir().join(format!("resotrack-h-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let src = tmp.join("use.c");
    std::fs::write(&src, body).unwrap();
    let out = Command::new(&gcc)
        .args([
            std_flag,
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-c",
            "-o",
        ])
        .arg(tmp.join("use.o"))
        .args(defines.iter().map(|d| format!("-D{d}")))
        .arg("-I")
        .arg(crate_dir().join("include"))
        .arg(&src)
        .output()
        .unwrap();
    Some(if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    })
}

#[test]
fn the_former_field_names_are_the_new_fields_for_one_release() {
    // issue 27: guard_threshold / guard_max_hold_s are now sensor_guard_*; a caller's
    // old spelling names the same member (the glibc way: a macro), and the struct
    // itself declares only the new names.
    let body = "#include <stddef.h>\n#include \"resotrack.h\"\n\
        _Static_assert(offsetof(resotrack_settings, guard_threshold)\n\
          == offsetof(resotrack_settings, sensor_guard_threshold), \"guard_threshold\");\n\
        _Static_assert(offsetof(resotrack_settings, guard_max_hold_s)\n\
          == offsetof(resotrack_settings, sensor_guard_max_hold_s), \"guard_max_hold_s\");\n\
        double f(resotrack_settings *s) { s->guard_threshold = 0.5; return s->sensor_guard_threshold; }\n";
    let Some(r) = compile_c("alias", body, "-std=c11", &[]) else {
        return;
    };
    r.unwrap();
    // Without the compatibility macros the former names are gone: not a field.
    let old = "#include \"resotrack.h\"\n\
        double f(resotrack_settings *s) { return s->guard_threshold; }\n";
    let r = compile_c("no-alias", old, "-std=c11", &["RESOTRACK_NO_DEPRECATED_NAMES"]).unwrap();
    assert!(r.unwrap_err().contains("guard_threshold"));
    let header = std::fs::read_to_string(crate_dir().join("include/resotrack.h")).unwrap();
    assert!(
        !header.contains("double guard_threshold;")
            && header.contains("double sensor_guard_threshold;")
    );
}
