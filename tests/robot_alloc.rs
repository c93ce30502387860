//! The analytic backend's hot path does not allocate (a counting global allocator checks it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use versatile::robot::{make_simulator, Backend, JointReference, PlanarChain, SimConfig};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn analytic_episode_does_not_allocate() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("robots/planar_3link.urdf");
    let chain = PlanarChain::from_urdf_file(path).unwrap();
    let config = SimConfig::default()
        .with_backend(Backend::Analytic)
        .with_gravity([0.0, -9.81, 0.0]);
    let mut sim = make_simulator(&chain, &config).unwrap();
    let (q, qd, qdd) = ([3.0, 0.2, -0.1], [0.5, -0.3, 0.2], [1.0, 2.0, -1.0]);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    sim.reset(&q, &[0.0; 3]).unwrap();
    for _ in 0..100 {
        sim.step_tracking(&JointReference::new(&q, &qd, &qdd))
            .unwrap();
        sim.step_passive().unwrap();
        let _ = sim.tip_position();
    }
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed) - before, 0);
}
