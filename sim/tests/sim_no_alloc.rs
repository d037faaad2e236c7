//! The simulation loop, with each of the paper's controllers, allocates nothing per cycle (the
//! trace is preallocated); checked with a counting global allocator in this test binary only.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use controllers::ControllerKind;
use reference::Case;
use sim::{SimConfig, Simulation};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if armed() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

// Only the test's own thread is counted: libtest's main thread allocates concurrently (its
// bookkeeping after spawning the test thread), which made a global count flaky under load.
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn armed() -> bool {
    // try_with: the allocator also runs during thread teardown, after the key is gone
    ARMED.try_with(Cell::get).unwrap_or(false)
}

/// Allocations this thread makes while running `f`.
fn allocations_in<R>(f: impl FnOnce() -> R) -> (u64, R) {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (ALLOCATIONS.load(Ordering::SeqCst) - before, r)
}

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
        let (allocated, ran) = allocations_in(|| sim.run_cycles(u64::MAX));
        assert_eq!(ran, 100);
        assert_eq!(allocated, 0, "{controller} allocated in the loop");
        assert_eq!(sim.finish().trace.len(), 100);
    }
}

#[test]
fn cycles_allocate_nothing_with_any_stimulus() {
    use reference::stimulus::{ChirpStimulusSpec, DwellSpec, ReversalSpec, StepSpec, TriangleSpec};
    use reference::StimulusSpec;
    let stimuli = [
        StimulusSpec::Step(StepSpec::new(3e-4, 1e-3)),
        StimulusSpec::SineDwells(DwellSpec::new(3e-4, 0.0, vec![20.0, 50.0, 100.0])),
        StimulusSpec::Chirp(ChirpStimulusSpec::new(3e-4, 0.0, 1.0, 100.0, 1.0)),
        StimulusSpec::Triangle(TriangleSpec::new(1e-3, 0.0)),
        StimulusSpec::Reversals(ReversalSpec::new(0.0, vec![1e-6, 1e-5])),
    ];
    for stimulus in stimuli {
        let cfg = SimConfig {
            controller: ControllerKind::C1,
            stimulus: Some(stimulus.clone()),
            duration_s: Some(1.0),
            rate_hz: 2000.0,
            ..SimConfig::default()
        };
        let mut sim = Simulation::new(&cfg, cfg.build_controller().unwrap(), 1).unwrap();
        let (allocated, ran) = allocations_in(|| sim.run_cycles(u64::MAX));
        assert_eq!(ran, 2000);
        assert_eq!(allocated, 0, "{} allocated in the loop", stimulus.kind());
    }
}
