#![no_main]
use libfuzzer_sys::fuzz_target;
use servo_wire::dynamixel::packet::{encode_instruction, encode_status, parse};
use pact_fuzz::Direction;

fuzz_target!(|data: &[u8]| {
    pact_fuzz::walk(data, parse, |f, dir| match dir {
        Direction::Status => encode_status(f.id, f.code, &f.params),
        Direction::Instruction => encode_instruction(f.id, f.code, &f.params),
    });
});
