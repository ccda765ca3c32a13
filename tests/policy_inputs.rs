//! What a checkpoint or an observation file may look like, decided as LeRobot decides it:
//! - a config.json without `type` is refused (LeRobot's draccus parsing refuses it), naming
//!   the file and the fix;
//! - f64 weights are cast to the model's f32 (PyTorch's `load_state_dict` does), giving the
//!   same actions;
//! - a state batched as [1, S] is a batch of one (LeRobot's `to_batch` step) and an integer
//!   state is promoted to float (the normaliser's arithmetic does): same actions as [S] f32;
//! - any other state shape, and integer camera pixels, are refused naming file and tensor.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use candle_core::{DType, Device, Tensor};
use pact::policy::checkpoint::{check_observation, parse_config};
use pact::policy::runtime::{predict_from_safetensors, ActPolicy};

const CASE: &str = "tests/fixtures/act/env_post_dec2";
const CAMERA_CASE: &str = "tests/fixtures/act/r18_post_1cam";

/// A copy of the fixture checkpoint `case` in a temporary directory.
fn copy_case(case: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let to = dir.path().join("ckpt");
    std::fs::create_dir_all(&to).unwrap();
    for entry in std::fs::read_dir(case).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
    }
    (dir, to)
}

fn load(path: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(path, &Device::Cpu).unwrap()
}

fn save(tensors: &HashMap<String, Tensor>, path: &Path) {
    candle_core::safetensors::save(tensors, path).unwrap();
}

fn predict(dir: &Path, obs: &Path) -> Vec<Vec<f32>> {
    let mut p = ActPolicy::from_dir(dir).unwrap();
    check_observation(obs, p.config()).unwrap();
    predict_from_safetensors(&mut p, obs).unwrap()
}

#[test]
fn a_config_without_type_is_refused_naming_the_file_and_the_fix() {
    let (_tmp, dir) = copy_case(CASE);
    let cfg = dir.join("config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cfg).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("type");
    std::fs::write(&cfg, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let e = ActPolicy::from_dir(&dir)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains(&cfg.display().to_string()),
        "names the file: {e}"
    );
    assert!(e.contains("\"type\": \"act\""), "says what to add: {e}");
}

#[test]
fn f64_weights_are_cast_to_f32_and_give_the_same_actions() {
    let (_tmp, dir) = copy_case(CASE);
    let obs = Path::new(CASE).join("inputs_0.safetensors");
    let want = predict(&dir, &obs);
    let weights = dir.join("model.safetensors");
    let f64s: HashMap<String, Tensor> = load(&weights)
        .into_iter()
        .map(|(k, t)| (k, t.to_dtype(DType::F64).unwrap()))
        .collect();
    save(&f64s, &weights);
    assert!(load(&weights).values().all(|t| t.dtype() == DType::F64));
    assert_eq!(predict(&dir, &obs), want);
}

#[test]
fn integer_weights_are_refused_naming_the_tensor() {
    let (_tmp, dir) = copy_case(CASE);
    let weights = dir.join("model.safetensors");
    let mut t = load(&weights);
    let name = t.keys().find(|k| k.ends_with(".weight")).unwrap().clone();
    let int = t[&name].to_dtype(DType::I64).unwrap();
    t.insert(name.clone(), int);
    save(&t, &weights);
    let e = ActPolicy::from_dir(&dir)
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains(&name) && e.contains("model.safetensors"), "{e}");
}

#[test]
fn a_batch_of_one_and_an_integer_state_are_taken_as_lerobot_takes_them() {
    let tmp = tempfile::tempdir().unwrap();
    let mut obs = load(&Path::new(CASE).join("inputs_0.safetensors"));
    // Whole-number state values, so the integer file holds exactly the same numbers.
    let state = obs["observation.state"]
        .affine(10.0, 0.0)
        .unwrap()
        .round()
        .unwrap();
    obs.insert("observation.state".into(), state.clone());
    let flat = tmp.path().join("flat.safetensors");
    save(&obs, &flat);
    let want = predict(Path::new(CASE), &flat);

    obs.insert("observation.state".into(), state.unsqueeze(0).unwrap());
    let batched = tmp.path().join("batched.safetensors");
    save(&obs, &batched);
    assert_eq!(predict(Path::new(CASE), &batched), want, "[1, 6]");

    obs.insert(
        "observation.state".into(),
        state.to_dtype(DType::I64).unwrap(),
    );
    let int = tmp.path().join("int.safetensors");
    save(&obs, &int);
    assert_eq!(predict(Path::new(CASE), &int), want, "i64");
}

#[test]
fn other_state_shapes_are_refused_naming_file_tensor_and_shape() {
    let tmp = tempfile::tempdir().unwrap();
    let obs = load(&Path::new(CASE).join("inputs_0.safetensors"));
    let p = ActPolicy::from_dir(Path::new(CASE)).unwrap();
    let state = obs["observation.state"].clone();
    for (label, bad) in [
        (
            "[2, 6]",
            Tensor::cat(&[&state, &state], 0).unwrap().reshape((2, 6)),
        ),
        ("[6, 1]", state.reshape((6, 1))),
        ("[3, 2]", state.reshape((3, 2))),
    ] {
        let mut o = obs.clone();
        o.insert("observation.state".into(), bad.unwrap());
        let path = tmp.path().join("bad.safetensors");
        save(&o, &path);
        let e = check_observation(&path, p.config())
            .err()
            .unwrap_or_else(|| panic!("{label} accepted"))
            .to_string();
        assert!(
            e.contains(&path.display().to_string())
                && e.contains("observation.state")
                && e.contains(label),
            "{label}: {e}"
        );
    }
}

#[test]
fn integer_camera_pixels_are_refused_with_the_fix() {
    let cfg_path = Path::new(CAMERA_CASE).join("config.json");
    let cfg = parse_config(&std::fs::read_to_string(&cfg_path).unwrap(), &cfg_path).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let mut obs = load(&Path::new(CAMERA_CASE).join("inputs_0.safetensors"));
    let path = tmp.path().join("obs.safetensors");
    save(&obs, &path);
    check_observation(&path, &cfg).expect("the fixture's own input is fine");
    let key = "observation.images.front";
    let pixels = obs[key]
        .affine(255.0, 0.0)
        .unwrap()
        .to_dtype(DType::U8)
        .unwrap();
    obs.insert(key.into(), pixels);
    save(&obs, &path);
    let e = check_observation(&path, &cfg)
        .expect_err("refused")
        .to_string();
    assert!(e.contains(key) && e.contains("255"), "{e}");
}

#[test]
fn policy_infer_refuses_a_bad_state_shape_and_takes_a_batch_of_one() {
    let tmp = tempfile::tempdir().unwrap();
    let mut obs = load(&Path::new(CASE).join("inputs_0.safetensors"));
    let state = obs["observation.state"].clone();
    let out = tmp.path().join("out.safetensors");
    let infer = |obs_path: &Path| {
        Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(["policy", "infer", "--checkpoint", CASE, "--obs"])
            .arg(obs_path)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    obs.insert("observation.state".into(), state.reshape((3, 2)).unwrap());
    let bad = tmp.path().join("bad.safetensors");
    save(&obs, &bad);
    let r = infer(&bad);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{stderr}");
    assert!(
        stderr.contains("bad.safetensors") && stderr.contains("[1, 6]"),
        "{stderr}"
    );
    obs.insert("observation.state".into(), state.unsqueeze(0).unwrap());
    let good = tmp.path().join("good.safetensors");
    save(&obs, &good);
    let r = infer(&good);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(load(&out)["action"].dims(), &[predict_len(), 6]);
}

fn predict_len() -> usize {
    let cfg_path = Path::new(CASE).join("config.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cfg_path).unwrap()).unwrap();
    v["chunk_size"].as_u64().unwrap() as usize
}
