//! The solver never allocates: a counting global allocator sees no allocation on this
//! thread during solves, paths and seed-table builds (cable-core is `no_std` without
//! `alloc`, so this checks that nothing of std leaks in through a dependency either).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use cable_core::{
    CalibratedSection, CountDomain, CountModel, CoverageEnvelope, IkSolver, IkTarget, Poly27, Robot, Section,
    THESIS_SECTION_OFFSET_RAD,
};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised
// thread-local Cell, which does not allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: the caller upholds alloc's contract.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller upholds dealloc's contract.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

/// A 27-term section with a curved model and its training counts.
fn section(section: Section<f64>, scale: f64) -> (CalibratedSection<f64>, [[f64; 3]; 40]) {
    let mut coefficients = [[0.0; 4]; 27];
    for (ch, k) in [9usize, 3, 1].into_iter().enumerate() {
        coefficients[k][0] = -2e-4 * scale;
        coefficients[k][1 + ch] = -3e-5 * scale;
    }
    coefficients[10][1] = 1e-8 * scale; // s1 s3
    let mut rows = [[0.0; 3]; 40];
    for (i, r) in rows.iter_mut().enumerate() {
        let a = i as f64;
        *r = [
            (a * 7.0) % 150.0,
            (a * 13.0) % 120.0,
            if i % 3 == 0 { 0.0 } else { (a * 5.0) % 90.0 },
        ];
    }
    let model = CountModel::Poly27(Poly27 {
        coefficients,
        domain: CountDomain {
            range: [[0.0, 150.0], [0.0, 120.0], [0.0, 90.0]],
            patterns: 0xff,
        },
    });
    (CalibratedSection { section, model }, rows)
}

#[test]
fn solves_paths_and_seed_tables_do_not_allocate() {
    let (middle, mrows) = section(Section::thesis_middle(), 0.5);
    let (distal, drows) = section(Section::thesis_distal(), 1.0);
    let robot = Robot::new(&[middle, distal], THESIS_SECTION_OFFSET_RAD).unwrap();
    let envelopes = [
        CoverageEnvelope::from_training_counts(&mrows, 1.0).unwrap(),
        CoverageEnvelope::from_training_counts(&drows, 1.0).unwrap(),
    ];
    // the box is the test's only allocation, before counting
    let mut solver = Box::new(IkSolver::new(&robot));
    let mut out = Box::new(
        [solver
            .solve(&IkTarget::position(robot.tip(&[0.0; 6]).unwrap()), &[0.0; 6])
            .unwrap(); 64],
    );
    let before = allocations();
    for (j, e) in envelopes.iter().enumerate() {
        solver.set_envelope(j, *e).unwrap();
    }
    let mut reached = 0;
    for i in 0..20 {
        let c = [
            mrows[i][0],
            mrows[i][1],
            mrows[i][2],
            drows[i][0],
            drows[i][1],
            drows[i][2],
        ];
        let target = robot.tip(&c).unwrap();
        let sol = solver.solve(&IkTarget::position(target), &[0.0; 6]).unwrap();
        reached += sol.converged as usize;
    }
    let start = [20.0, 10.0, 0.0, 30.0, 0.0, 20.0];
    let goal = robot.tip(&[25.0, 12.0, 0.0, 35.0, 0.0, 25.0]).unwrap();
    let steps = solver.path_steps(&start, &[goal], 0.002).unwrap();
    assert!(steps <= out.len());
    solver.path(&start, &[goal], 0.002, &mut out[..]).unwrap();
    assert_eq!(allocations(), before, "the solver allocated");
    // and the solves did something, and the counter does count
    assert!(reached >= 15, "{reached}");
    let probe = allocations();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert_eq!(allocations(), probe + 1);
}
