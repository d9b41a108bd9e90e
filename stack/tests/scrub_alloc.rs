//! STK-012: the weight scrub's housekeeping tick on the fixed-memory runtime allocates nothing.
//! Its own test binary: the counting global allocator would count every other test's too.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use stack::pilot::LearnedPilot;
use stack::scrub::Scrubber;
use stack::{Method, Precision, SensorPreset};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|a| a.set(a.get() + 1));
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|a| a.set(a.get() + 1));
        System.realloc(p, l, new)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// STK-012: on the fixed-memory runtime (f32 and int8) three whole scrub passes over the shipped
/// ta-ppo's buffers find nothing and allocate nothing; one flipped bit is then found within a
/// pass.
#[test]
fn stk_012_the_fixed_memory_scrub_tick_allocates_nothing() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights");
    let method = Method::TaPpo;
    for precision in [Precision::F32, Precision::Int8] {
        let mut pilot = LearnedPilot::load(
            method,
            &method.weights_path(std::path::Path::new(dir)),
            SensorPreset::Train.camera_size(),
        )
        .and_then(|p| p.into_fixed_memory(method, precision))
        .expect("the shipped ta-ppo loads");
        assert!(pilot.is_fixed_memory());
        let mut scrubber = Scrubber::new(&mut pilot.memory()).expect("digests");
        let ticks = 3 * scrubber.ticks_per_pass();
        let before = ALLOCS.with(Cell::get);
        for _ in 0..ticks {
            let found = scrubber.tick(&mut pilot.memory());
            assert!(
                matches!(found, Ok(None)),
                "{precision:?}: the loaded network is clean"
            );
        }
        let allocs = ALLOCS.with(Cell::get) - before;
        assert_eq!(
            allocs, 0,
            "{precision:?}: {allocs} allocations in {ticks} ticks"
        );
        stack::scrub::flip_bit(pilot.memory(), 0x1234_5678_9abc).expect("flips");
        let found = (0..scrubber.ticks_per_pass())
            .find_map(|_| scrubber.tick(&mut pilot.memory()).expect("reads"));
        assert!(
            found.is_some(),
            "{precision:?}: the flip is found within a pass"
        );
    }
}
