//! `pact train` leaves out the episodes tagged as failed demonstrations (`info.json`
//! `failed_episodes`) and says how many; `--include-failed` trains on them; a dataset of
//! failed demonstrations only is refused with the flag named.

mod common;

use common::cli::{pact, short_sim_session, TINY_MODEL};

#[test]
fn training_skips_failed_demonstrations_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let root_s = root.to_str().unwrap();
    let s = short_sim_session(dir.path());
    let o = pact(&[
        "record",
        "--session",
        s.to_str().unwrap(),
        "--episodes",
        "3",
        "--root",
        root_s,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let tag = |eps: serde_json::Value| {
        let p = root.join("meta/info.json");
        let mut info: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        info["failed_episodes"] = eps;
        std::fs::write(&p, serde_json::to_string_pretty(&info).unwrap()).unwrap();
    };
    let train = |out: &str, extra: &[&str]| {
        let out = dir.path().join(out);
        pact(
            &[
                &[
                    "train", "--root", root_s, "--arch", "act", "--dim", "32", "--steps", "1",
                ],
                TINY_MODEL,
                &[
                    "--save-every",
                    "0",
                    "--val-frac",
                    "0",
                    "--out",
                    out.to_str().unwrap(),
                ],
                extra,
            ]
            .concat(),
        )
    };
    tag(serde_json::json!([1]));
    let o = train("m1", &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("skipping 1 failed demonstration(s) (episodes 1); --include-failed"),
        "{err}"
    );
    assert!(err.contains("loading 2 episodes"), "{err}");

    let o = train("m2", &["--include-failed"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("including 1 failed demonstration(s)"), "{err}");
    assert!(err.contains("loading 3 episodes"), "{err}");

    tag(serde_json::json!([0, 1, 2]));
    let o = train("m3", &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "nothing left to train on: {err}");
    assert!(
        err.contains("all 3 episodes are tagged") && err.contains("--include-failed"),
        "{err}"
    );
    assert!(!dir.path().join("m3/model.safetensors").exists());
}
