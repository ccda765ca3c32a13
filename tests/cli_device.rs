//! `--device cpu|cuda[:N]` of `pact train`, `pact eval`, `pact policy infer|bench` and
//! `pact experiment table`, and the session's `[policy] device`: a device this build cannot run
//! fails in one line naming the fix, before any file is read; a misspelt one is refused by
//! the parser. (`--device cpu`, the default, is what every other CLI test runs.)

mod common;

use std::path::Path;

use common::cli::pact;
use pact::control::wiring::session_options;
use pact::policy::PolicyDevice;
use pact::session::Session;

/// The session file the console reads, with `[policy]` replaced by `policy`.
fn session_with(policy: &str) -> Result<Session, String> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sessions/sim-feeding.toml"
    ))
    .unwrap();
    let base = &text[..text.find("[policy]").expect("a [policy] section")];
    let text = format!("{base}[policy]\n{policy}\n");
    Session::parse(&text, Path::new("sim-feeding.toml")).map_err(|e| e.to_string())
}

#[cfg(not(feature = "cuda"))]
#[test]
fn cuda_without_the_feature_fails_in_one_line_before_reading_anything() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing");
    let missing = missing.to_str().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let runs: [&[&str]; 5] = [
        &["train", "--root", missing, "--out", out, "--device", "cuda"],
        &[
            "eval", "--policy", missing, "--task", "feeding", "--device", "cuda",
        ],
        &[
            "policy",
            "infer",
            "--checkpoint",
            missing,
            "--obs",
            missing,
            "--out",
            out,
            "--device",
            "cuda:1",
        ],
        &[
            "policy",
            "latency",
            "--checkpoint",
            missing,
            "--device",
            "cuda",
        ],
        &["experiment", "table", "--out", out, "--device", "cuda:1"],
    ];
    for args in runs {
        let o = pact(args);
        let err = String::from_utf8_lossy(&o.stderr);
        let device = args[args.len() - 1];
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 1, "{args:?}: {err}");
        assert!(
            lines[0].starts_with(&format!(
                "error: --device {device}: this pact was built without CUDA"
            )) && lines[0].contains("--features cuda"),
            "{args:?}: {err}"
        );
        assert!(!Path::new(out).join("config.json").exists(), "{args:?}");
    }
}

#[test]
fn a_misspelt_device_is_refused_naming_the_choices() {
    let o = pact(&["policy", "latency", "--checkpoint", "x", "--device", "gpu"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("expected cpu, cuda or cuda:N"), "{err}");
}

#[test]
fn the_sessions_policy_device_is_parsed_checked_and_used_to_load() {
    assert_eq!(session_with("").unwrap().policy.device, None);
    let s = session_with("device = \"cuda:2\"").unwrap();
    assert_eq!(s.policy.device, Some(PolicyDevice::Cuda(2)));
    let err = session_with("device = \"tpu\"").unwrap_err();
    assert!(err.contains("expected cpu, cuda or cuda:N"), "{err}");
    // The console's start-up load goes to that device: without CUDA it is refused, in one
    // line, before the checkpoint is read.
    if !cfg!(feature = "cuda") {
        let s = session_with("checkpoint = \"no-such-model\"\ndevice = \"cuda\"").unwrap();
        let err = session_options(&s)
            .err()
            .expect("cuda is refused")
            .to_string();
        assert!(err.starts_with("no-such-model: cannot load"), "{err}");
        assert!(
            err.contains("--device cuda: this pact was built without CUDA"),
            "{err}"
        );
        assert!(!err.contains('\n'), "{err}");
    }
}
