//! The weighted model's query allocates nothing once its thread's scratch has grown
//! (issue 12): counted by a global allocator that counts this thread's allocations only.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use promp_rollout::model::regression::RegressionConfig;
use promp_rollout::model::{DynamicsModel, LocalModel, Samples, WeightedModel};

struct Counting;

thread_local! {
    /// `Some(count)` while this thread counts.
    static COUNT: Cell<Option<usize>> = const { Cell::new(None) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        COUNT.with(|c| c.set(c.get().map(|n| n + 1)));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(Some(0)));
    f();
    COUNT.with(|c| c.replace(None)).unwrap_or(0)
}

/// A double-pendulum-like data set: states along a few smooth curves, `ẏ` from an affine
/// map of `x = [y; u; 1]`.
fn samples(range: std::ops::Range<usize>) -> Samples {
    let mut s = Samples::with_capacity(2, range.len());
    for i in range {
        let (t, c) = (i as f64 * 0.01, (i % 5) as f64);
        let y = [(t + c).sin(), (t + c).cos(), 0.5 * (1.3 * t).sin() + 0.1 * c, (0.7 * t).cos()];
        let u = [(3.1 * t).sin(), (2.3 * t + c).cos()];
        s.push(&y, &u, &[y[1], -y[0] + u[0], y[3], -y[2] + 0.5 * u[1]]);
    }
    s
}

#[test]
fn weighted_queries_allocate_nothing() {
    let cfg = RegressionConfig {
        neighbours: 100,
        qdot_prior_var: 1e-5,
        prior_var: 1e6,
        pinv_rcond: 1e-4,
        position_prior_step: 0.0,
    };
    let mut model = WeightedModel::fit(2, &samples(0..1500), &cfg).unwrap();
    // Online growth too: the recent tree is searched as well.
    model.absorb(&samples(1500..1700)).unwrap();
    let ys: Vec<[f64; 4]> = (0..500)
        .map(|i| {
            let t = i as f64 * 0.013;
            [t.sin() + 0.05, t.cos(), 0.4 * t.sin(), (0.7 * t).cos() - 0.02]
        })
        .collect();
    let (mut lm, mut lm32) = (LocalModel::<f64>::new(2), LocalModel::<f32>::new(2));
    let run = |lm: &mut LocalModel<f64>, lm32: &mut LocalModel<f32>| {
        for y in &ys {
            model.local_model(y, lm);
            model.local_model(&y.map(|v| v as f32), lm32);
            // A far jump: no bound from the previous query.
            model.local_model(&[-y[0], y[1], -y[2], y[3]], lm);
        }
    };
    // The first queries grow this thread's scratch.
    run(&mut lm, &mut lm32);
    assert_eq!(allocations(|| run(&mut lm, &mut lm32)), 0);
    // The counter does see allocations (the diagnostic returns a Vec).
    assert!(allocations(|| drop(model.neighbour_weights(&ys[0]))) > 0);
    assert!(lm.b_pinv.iter().any(|&v| v != 0.0) && lm32.h.iter().all(|v| v.is_finite()));
}
