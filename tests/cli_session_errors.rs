//! A misspelled `--session` path is reported once: the path and the OS error, not the OS
//! error a second time from the error's cause chain.

use std::process::Command;

#[test]
fn a_missing_session_file_names_the_path_and_its_os_error_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("sesions").join("sim-feeding.toml");
    let m = missing.to_str().unwrap();
    for args in [
        vec!["replay", "--root", "x", "--episode", "0", "--session", m],
        vec!["record", "--episodes", "1", "--session", m],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?}: {err}");
        assert!(err.contains(m), "{args:?}: the path is not named: {err}");
        assert_eq!(
            err.matches("No such file or directory").count(),
            1,
            "{args:?}: {err}"
        );
    }
}
