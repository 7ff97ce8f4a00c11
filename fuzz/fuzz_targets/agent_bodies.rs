#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| hssv_fuzz::targets::agent_bodies(data));
