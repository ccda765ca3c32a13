//! Real-backend test set-up shared by the emulator tests: the calibration values the tests
//! use, LeRobot calibrations built from them, emulated servo chains (optionally with that
//! calibration already in EEPROM, as after `pact calibrate`), and SO-101 drivers on them with
//! short bus timeouts.

use std::path::Path;
use std::time::Duration;

use pact::robot::bus::BusConfig;
use pact::robot::calibration::Calibration;
use pact::robot::emulator::{Emulator, EmulatorConfig, EmulatorHandle};
use pact::robot::protocol::Protocol;
use pact::robot::serial_arm::SerialArm;
use pact::robot::{so_arm, Follower};

/// (homing_offset, range_min, range_max) per joint.
pub type CalValues = [(i64, i64, i64); 6];

/// An SO-101 calibration as `pact calibrate` / LeRobot would write it.
pub const SO_CAL: CalValues = [
    (-1399, 874, 2979),
    (-766, 970, 3048),
    (1011, 1005, 3219),
    (-877, 908, 3076),
    (1512, 0, 4095),
    (1316, 2021, 3469),
];

/// A Koch calibration.
pub const KOCH_CAL: CalValues = [
    (-1024, 0, 4095),
    (512, 1000, 3000),
    (0, 900, 3100),
    (-300, 800, 3000),
    (100, 0, 4095),
    (0, 2000, 2900),
];

/// The calibration for `values`: ids 1–6, drive mode 0 on every motor.
pub fn calibration(values: CalValues) -> Calibration {
    let offsets = values.map(|(off, _, _)| off);
    let ranges = values.map(|(_, lo, hi)| (lo, hi));
    pact::robot::calibration::procedure::build(
        "so101_follower",
        [1, 2, 3, 4, 5, 6],
        &offsets,
        &ranges,
    )
}

/// An emulated 6-servo chain (ids 1–6), with `tweak` applied to its configuration.
pub fn emulator(protocol: Protocol, tweak: impl FnOnce(&mut EmulatorConfig)) -> EmulatorHandle {
    let mut cfg = EmulatorConfig::new(protocol, vec![1, 2, 3, 4, 5, 6]);
    tweak(&mut cfg);
    Emulator::spawn(cfg).expect("emulator")
}

/// An emulated 6-servo chain whose EEPROM already holds `values` (as after `pact calibrate`).
pub fn calibrated_emulator(
    protocol: Protocol,
    model: Option<u16>,
    values: CalValues,
) -> EmulatorHandle {
    let emu = emulator(protocol, |c| c.model_number = model);
    for (i, (off, lo, hi)) in values.iter().enumerate() {
        emu.with_servo(i as u8 + 1, |s| {
            s.set("Homing_Offset", *off as i32);
            s.set("Min_Position_Limit", *lo as i32);
            s.set("Max_Position_Limit", *hi as i32);
            s.refresh();
        })
        .expect("servo exists");
    }
    emu
}

/// Short bus timeouts: a dropped reply costs 20 ms, not the default.
pub fn fast(arm: &mut SerialArm) {
    arm.set_bus_config(BusConfig {
        timeout: Duration::from_millis(20),
        retries: 2,
    });
}

/// An SO-101 follower driver on `emu` whose calibration has been written into the servos.
/// Opened, not connected.
pub fn so101_with_calibration_written(emu: &EmulatorHandle) -> SerialArm {
    let spec = so_arm::follower(so_arm::SoVariant::So101, true);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(SO_CAL)).unwrap();
    fast(&mut arm);
    arm.open().unwrap();
    arm.write_calibration().unwrap();
    arm
}

/// The same, connected (configured; torque stays off until `set_torque(true)`).
pub fn calibrated_so101(emu: &EmulatorHandle) -> SerialArm {
    let mut arm = so101_with_calibration_written(emu);
    Follower::connect(&mut arm).unwrap();
    arm
}

/// Save `values` as the calibration file `<dir>/<id>.json`.
pub fn save_calibration(dir: &Path, id: &str, values: CalValues) {
    calibration(values)
        .save(&dir.join(format!("{id}.json")))
        .expect("calibration saved");
}
