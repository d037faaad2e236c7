//! The simulation loop, with each of the paper's controllers, allocates nothing per cycle (the
//! trace is preallocated); checked with a counting global allocator in this test binary only.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use spoolbench_core::controllers::ControllerKind;
use spoolbench_core::reference::Case;
use spoolbench_core::sim::{SimConfig, Simulation};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn cycles_allocate_nothing_for_any_controller() {
    for controller in ControllerKind::ALL {
        let cfg = SimConfig {
            controller,
            duration_s: Some(0.05),
            delay_periods: 1.0,
            rate_hz: 2000.0,
            ..SimConfig::paper(Case::Two)
        };
        let mut sim = Simulation::new(&cfg, cfg.build_controller().unwrap(), 1).unwrap();
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let ran = sim.run_cycles(u64::MAX);
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(ran, 100);
        assert_eq!(after - before, 0, "{controller} allocated in the loop");
        assert_eq!(sim.finish().trace.len(), 100);
    }
}
