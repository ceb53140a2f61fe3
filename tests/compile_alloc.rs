//! `Tape::eval` does not allocate: a counting global allocator sees no allocation on the
//! evaluating thread while a whole maglev design is evaluated many times.
//!
//! Its own test binary, because the allocator is process-wide; the count is per thread so
//! the test harness's own threads cannot disturb it.

use gpebo::compile::Tape;
use gpebo::expr::Expr;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    // `const` initialisation: no lazy set-up (which could itself allocate) inside `alloc`.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: defers to `System` for every operation; only counts on the side.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        System.alloc_zeroed(layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        System.realloc(ptr, layout, new_size)
    }
}

/// `try_with`: an allocation during thread teardown must not panic inside the allocator.
fn count() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn eval_does_not_allocate() {
    let model = gpebo::model::resolve("maglev").unwrap();
    let d = gpebo::design::design(&model, &Default::default()).unwrap();
    let r = &d.regression;
    let exprs: Vec<Expr> = d
        .immersion
        .w
        .iter()
        .flatten()
        .chain(&d.immersion.l)
        .chain(
            r.equations
                .iter()
                .flat_map(|e| std::iter::once(&e.y).chain(&e.psi)),
        )
        .chain(&d.model.dynamics)
        .cloned()
        .collect();
    let tape = Tape::compile(&exprs, r.symbols.len(), &d.model.parameters);
    let mut inputs = vec![0.7; r.symbols.len()];
    let mut scratch = vec![0.0; tape.scratch_len()];
    let mut out = vec![0.0; tape.n_outputs()];

    // The counter works: a `Vec` with capacity is seen.
    let before = allocations();
    drop(std::hint::black_box(Vec::<f64>::with_capacity(8)));
    assert!(
        allocations() > before,
        "the counting allocator is not in use"
    );

    let before = allocations();
    for i in 0..1000 {
        let k = i % inputs.len();
        inputs[k] = 0.5 + (i as f64) * 1e-3;
        tape.eval(&inputs, &mut scratch, &mut out);
        std::hint::black_box(&out);
    }
    assert_eq!(allocations() - before, 0, "Tape::eval allocated");
}
