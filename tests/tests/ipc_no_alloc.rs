//! What the running core loop allocates, pinned exactly: a counting global allocator watches the
//! core thread from cycle 20 to the last cycle, with a fake daemon answering over iceoryx2 and
//! periodic CoreStats snapshots and feedback misses both exercised.
//!
//! The loop's own code allocates nothing. iceoryx2 0.10 does: every publisher loan (`send_copy`
//! and `loan_uninit` alike) creates one `Rc` for the sample's shared state and frees it on send
//! (`ChunkMutSharedState::new`), so each published sample costs exactly one malloc/free pair of
//! the same size (served by glibc's per-thread tcache; `rt_setup` disables heap trimming and
//! mmap so that it never reaches the kernel). Receiving allocates nothing. Any other allocation
#![doc = "on the real-time path breaks this test."]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use controllers::{Controller, Estimates};
use daemon::daemon_ports::DaemonPorts;
use ipc_contract::{command_flags, Feedback};
use reference::RefSample;
use rt_core::ports::CorePorts;
use rt_core::rt::{self, AxisLoop, LoopConfig};

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}
static ALLOCS_WHILE_ARMED: AtomicU64 = AtomicU64::new(0);
static FREES_WHILE_ARMED: AtomicU64 = AtomicU64::new(0);

fn armed() -> bool {
    // try_with: the thread-local may be gone during thread teardown
    ARMED.try_with(|a| a.get()).unwrap_or(false)
}

fn note() {
    if armed() {
        ALLOCS_WHILE_ARMED.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if armed() {
            FREES_WHILE_ARMED.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Proportional;

impl Controller for Proportional {
    fn name(&self) -> &'static str {
        "P"
    }
    fn step(&mut self, position_m: f64, reference: &RefSample) -> f64 {
        1e4 * (reference.position_m - position_m)
    }
    fn estimates(&self) -> Estimates {
        Estimates::NONE
    }
    fn reset(&mut self) {}
}

#[test]
fn the_running_loop_allocates_only_iceoryx2s_one_rc_per_published_sample() {
    const CYCLES: u64 = 1000;
    const ARM_AT: u64 = 20;
    // well before the end, so that overruns cannot skip the disarming cycle on a loaded machine
    const DISARM_AT: u64 = CYCLES - 40;
    let bench = format!("a-noalloc-{}", std::process::id());
    let ready = Arc::new(AtomicBool::new(false));
    let daemon_ready = ready.clone();
    let daemon_bench = bench.clone();
    let daemon = thread::spawn(move || -> Vec<u64> {
        let mut stats_cycles = Vec::new();
        let mut ports = DaemonPorts::open(&daemon_bench).unwrap();
        daemon_ready.store(true, Ordering::SeqCst);
        let end = Instant::now() + Duration::from_secs(60);
        let mut fin = false;
        while !fin && Instant::now() < end {
            ports.wait(Duration::from_millis(50)).unwrap();
            while let Some(cs) = ports.recv_cycle_start().unwrap() {
                // every 50th cycle unanswered: the miss path runs too
                if cs.cycle % 50 != 7 {
                    ports
                        .send_feedback(Feedback {
                            cycle: cs.cycle,
                            ..Feedback::default()
                        })
                        .unwrap();
                }
            }
            while let Some(c) = ports.recv_command().unwrap() {
                fin |= c.flags & command_flags::FINAL != 0;
            }
            while let Some(s) = ports.recv_stats().unwrap() {
                if !s.final_sample {
                    stats_cycles.push(s.cycle);
                }
            }
        }
        stats_cycles
    });
    while !ready.load(Ordering::SeqCst) {
        thread::sleep(Duration::from_millis(1));
    }

    let ports = CorePorts::open(&bench).unwrap();
    let cfg = LoopConfig {
        total_cycles: Some(CYCLES),
        stats_every: 50,
        max_consecutive_misses: 3,
        start_lead: Duration::from_millis(20),
        ..LoopConfig::new(timing::RunTiming::new(500.0).unwrap())
    };
    let stop = AtomicBool::new(false);
    // The reference is called once per cycle, inside the loop, between sending CycleStart(k)
    // and Command(k): it arms the counter from cycle ARM_AT and disarms it at DISARM_AT.
    // Armed after cycle k's reference call: Command(k), maybe CoreStats(k), CycleStart(next).
    let armed_range = ARM_AT..DISARM_AT;
    let mut armed_cycles = 0u64;
    let reference = |k: u64| {
        let arm = armed_range.contains(&k);
        armed_cycles += arm as u64;
        ARMED.with(|a| a.set(arm));
        RefSample::default()
    };
    let mut axes = [AxisLoop::new(Proportional, reference)];
    let report = rt::run(&ports, &mut axes, &cfg, 0, &stop).unwrap();
    ARMED.with(|a| a.set(false));
    let stats_cycles = daemon.join().unwrap();
    let armed_stats = stats_cycles
        .iter()
        .filter(|c| (ARM_AT..DISARM_AT).contains(c))
        .count() as u64;

    // how many cycles ran armed is the host's (a starved loop skips grid points); the core
    // publishes its stats every 50 cycles it runs, so the armed window holds that many
    eprintln!("{armed_cycles} cycles and {armed_stats} stats samples ran armed");
    assert!(armed_cycles >= 1, "the loop ran while armed");
    assert!(
        armed_stats >= armed_cycles / 50,
        "the stats path ran while armed"
    );
    assert!(report.stats.missed_feedback >= 1, "the miss path ran");
    let published = 2 * armed_cycles + armed_stats;
    assert_eq!(ALLOCS_WHILE_ARMED.load(Ordering::Relaxed), published);
    assert_eq!(FREES_WHILE_ARMED.load(Ordering::Relaxed), published);
}
