#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| aeronav_fuzzing::config_record(data));
