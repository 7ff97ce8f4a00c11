#![no_main]
// Counts what each compilation holds, as the `hssv` binary does, so the ceiling applies.
#[global_allocator]
static ALLOCATOR: scenario::memory::Budgeted = scenario::memory::Budgeted;
libfuzzer_sys::fuzz_target!(|data: &[u8]| hssv_fuzz::targets::scenario(data));
