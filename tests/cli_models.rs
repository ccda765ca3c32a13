//! `pact models` searches where the console's Models screen does: the session's
//! `[policy] search`, then every `--models DIR` (one rule for both), and names each searched
//! directory with where it came from. `pact --models DIR <subcommand>` is refused.

use std::path::Path;
use std::process::Command;

/// A checkpoint directory: the config and weights of a committed LeRobot fixture.
fn checkpoint(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/act/env_post_te");
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(fixture.join(f), dir.join(f)).unwrap();
    }
}

fn models(cwd: &Path, args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_pact"))
        .arg("models")
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn models_searches_the_sessions_policy_search_or_models_dir_and_says_where() {
    let dir = tempfile::tempdir().unwrap();
    let zoo = dir.path().join("zoo");
    checkpoint(&zoo.join("m1"));
    let other = dir.path().join("other");
    checkpoint(&other.join("m2"));
    // Not searched by this session: the old fixed default.
    checkpoint(&dir.path().join("models").join("m0"));
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sessions/sim-feeding.toml"
    ))
    .unwrap()
    .replace("search = [\"models\"]", "search = [\"zoo\"]");
    std::fs::write(dir.path().join("s.toml"), text).unwrap();

    let out = models(dir.path(), &["--session", "s.toml"]);
    assert!(out.contains("zoo/m1"), "{out}");
    assert!(!out.contains("m0") && !out.contains("m2"), "{out}");
    assert!(
        out.contains("searched zoo (s.toml [policy] search)"),
        "{out}"
    );

    // --models adds to the session's search, as the console's --models does.
    let o = other.to_str().unwrap();
    let out = models(dir.path(), &["--session", "s.toml", "--models", o]);
    assert!(out.contains("other/m2") && out.contains("zoo/m1"), "{out}");
    assert!(!out.contains("m0"), "{out}");
    assert!(
        out.contains(&format!(
            "searched zoo (s.toml [policy] search), {o} (--models)"
        )),
        "{out}"
    );
    // Listed once when given twice.
    let out = models(dir.path(), &["--session", "s.toml", "--models", "zoo"]);
    assert_eq!(out.matches("zoo/m1").count(), 1, "{out}");

    // A session whose search is empty: only --models, and the listing says so.
    let empty = std::fs::read_to_string(dir.path().join("s.toml"))
        .unwrap()
        .replace("search = [\"zoo\"]", "search = []");
    std::fs::write(dir.path().join("e.toml"), empty).unwrap();
    let out = models(dir.path(), &["--session", "e.toml"]);
    assert!(
        out.contains("no checkpoints found")
            && out.contains("e.toml has an empty [policy] search (pass --models DIR)"),
        "{out}"
    );
    let out = models(dir.path(), &["--session", "e.toml", "--models", "nowhere"]);
    assert!(
        out.contains("no checkpoints found") && out.contains("searched nowhere (--models)"),
        "{out}"
    );
}

#[test]
fn the_console_flag_before_a_subcommand_is_refused_not_ignored() {
    let o = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["--models", "zoo", "models"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("pact models --models DIR"), "{err}");
}
