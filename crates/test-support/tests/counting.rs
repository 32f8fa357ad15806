//! The counting allocator counts: an allocation inside `counted` is seen, one outside is not,
//! and the split predicate sends allocations to the other count.

use spfc_test_support::{Counting, counted};
use std::cell::Cell;

thread_local! {
    static APART: Cell<bool> = const { Cell::new(false) };
}

fn apart() -> bool {
    APART.try_with(Cell::get).unwrap_or(false)
}

#[global_allocator]
static A: Counting = Counting::split_by(apart);

#[test]
fn allocations_are_counted_only_inside_and_split_by_the_predicate() {
    let outside = std::hint::black_box(vec![0u8; 32]);
    let (v, c) = counted(|| std::hint::black_box(vec![1u8; 64]));
    assert_eq!((c.ours, c.split), (1, 0), "{c:?}");
    let (_, c) = counted(|| {
        APART.with(|a| a.set(true));
        let w = std::hint::black_box(vec![2u8; 16]);
        APART.with(|a| a.set(false));
        w
    });
    assert_eq!((c.ours, c.split), (0, 1), "{c:?}");
    let (_, c) = counted(|| std::hint::black_box(v.len() + outside.len()));
    assert_eq!(c.ours + c.split, 0);
}
