#![no_main]
use libfuzzer_sys::fuzz_target;
use servo_wire::feetech::packet::{encode, parse};

fuzz_target!(|data: &[u8]| {
    pact_fuzz::walk(data, parse, |f, _| encode(f.id, f.code, &f.params));
});
