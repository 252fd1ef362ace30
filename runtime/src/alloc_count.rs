//! The global allocator of every process of the stack: it counts the calls that reach the system
//! heap, and, once a process's loop has reached its steady state ([`serve_small_blocks_from_pool`],
//! after its first `STEADY_STATE_AFTER` cycles), serves small blocks from a fixed, pre-reserved
//! pool instead of the system heap.
//!
//! Why the pool: iceoryx2 0.10 builds a 48-byte reference-counted control block for every sample
//! it loans (`ChunkMutSharedState::new` in `iceoryx2-0.10.0/src/port/details/
//! chunk_mut_shared_state.rs`, an `Rc`), so a publisher cannot send without one allocation, and
//! frees it when the sample is sent. A real-time loop must not call into malloc (unbounded time,
//! locks, page faults), so that block comes from here: a static array of [`POOL_BLOCKS`] blocks of
//! [`POOL_BLOCK_BYTES`] with a lock-free bitmap, O(1) in the steady state (the block just freed
//! is the one taken again), inside the process image (locked by `mlockall` under `--rt`). A
//! request the pool cannot serve (too big, over-aligned, pool full) goes to the system heap and
//! is counted there, so a loop that does allocate for real still shows it.

use shared::loop_stats::AllocationCounts;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// The size (and the largest alignment) of one pool block.
pub const POOL_BLOCK_BYTES: usize = 64;
/// Blocks in the pool (256 KiB).
pub const POOL_BLOCKS: usize = 4096;
const WORDS: usize = POOL_BLOCKS / 64;

#[repr(C, align(64))]
struct PoolMemory(UnsafeCell<[[u8; POOL_BLOCK_BYTES]; POOL_BLOCKS]>);

// SAFETY: a block is handed to one owner at a time, by the atomic bitmap `USED`.
unsafe impl Sync for PoolMemory {}

static POOL: PoolMemory = PoolMemory(UnsafeCell::new([[0; POOL_BLOCK_BYTES]; POOL_BLOCKS]));
/// Bit b of word w set: block 64 w + b is taken.
static USED: [AtomicU64; WORDS] = [const { AtomicU64::new(0) }; WORDS];
/// The word the last block came from (where a free one most likely is).
static HINT: AtomicUsize = AtomicUsize::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);
static HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_IN_USE: AtomicU64 = AtomicU64::new(0);
static POOL_HIGH_WATER: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting its calls, with the small-block pool in front of it once armed.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

fn pool_base() -> usize {
    POOL.0.get() as usize
}

fn in_pool(ptr: *mut u8) -> bool {
    let p = ptr as usize;
    p >= pool_base() && p < pool_base() + POOL_BLOCKS * POOL_BLOCK_BYTES
}

/// A free block for `layout`, if the pool is armed, the layout fits and a block is free.
fn take_block(layout: Layout) -> Option<*mut u8> {
    if !ARMED.load(Ordering::Relaxed)
        || layout.size() > POOL_BLOCK_BYTES
        || layout.align() > POOL_BLOCK_BYTES
    {
        return None;
    }
    let hint = HINT.load(Ordering::Relaxed);
    for offset in 0..WORDS {
        let w = (hint + offset) % WORDS;
        let mut current = USED[w].load(Ordering::Relaxed);
        while current != u64::MAX {
            let bit = (!current).trailing_zeros() as usize;
            match USED[w].compare_exchange_weak(
                current,
                current | (1 << bit),
                Ordering::Acquire,
                Ordering::Relaxed,
            ) {
                Ok(_) => {
                    HINT.store(w, Ordering::Relaxed);
                    POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
                    let in_use = POOL_IN_USE.fetch_add(1, Ordering::Relaxed) + 1;
                    POOL_HIGH_WATER.fetch_max(in_use, Ordering::Relaxed);
                    return Some((pool_base() + (w * 64 + bit) * POOL_BLOCK_BYTES) as *mut u8);
                }
                Err(now) => current = now,
            }
        }
    }
    None
}

/// Gives a pool block back.
fn return_block(ptr: *mut u8) {
    let index = (ptr as usize - pool_base()) / POOL_BLOCK_BYTES;
    USED[index / 64].fetch_and(!(1 << (index % 64)), Ordering::Release);
    POOL_IN_USE.fetch_sub(1, Ordering::Relaxed);
}

// SAFETY: a pool block is POOL_BLOCK_BYTES long, aligned to POOL_BLOCK_BYTES, and owned by one
// caller from `take_block` to `return_block`; everything else is forwarded unchanged to the system
// allocator, and a pointer goes back to the allocator it came from (decided by its address).
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if let Some(block) = take_block(layout) {
            return block;
        }
        HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if let Some(block) = take_block(layout) {
            // SAFETY: the block is ours and at least `layout.size()` long.
            unsafe { block.write_bytes(0, layout.size()) };
            return block;
        }
        HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if in_pool(ptr) {
            return_block(ptr);
        } else {
            // SAFETY: it came from the system allocator with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if !in_pool(ptr) {
            HEAP_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            // SAFETY: it came from the system allocator with this layout.
            return unsafe { System.realloc(ptr, layout, new_size) };
        }
        // SAFETY: the caller guarantees a valid new layout of the same alignment.
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        // SAFETY: a valid, non-zero layout (the caller's contract).
        let fresh = unsafe { self.alloc(new_layout) };
        if !fresh.is_null() {
            // SAFETY: both blocks are live and at least the smaller size long; they differ.
            unsafe { std::ptr::copy_nonoverlapping(ptr, fresh, layout.size().min(new_size)) };
            return_block(ptr);
        }
        fresh
    }
}

/// From now on, blocks of up to [`POOL_BLOCK_BYTES`] come from the pool (the executor calls this
/// when a loop reaches its steady state; start-up and the first cycles keep the system heap, so
/// their long-lived blocks stay out of the pool).
pub fn serve_small_blocks_from_pool() {
    ARMED.store(true, Ordering::Relaxed);
}

/// The counts so far (all zero forever where the counting allocator is not the global one).
pub fn counts() -> AllocationCounts {
    AllocationCounts {
        heap: HEAP_ALLOCATIONS.load(Ordering::Relaxed),
        pool: POOL_ALLOCATIONS.load(Ordering::Relaxed),
        pool_high_water: POOL_HIGH_WATER.load(Ordering::Relaxed),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The allocator is exercised directly (not installed), so the test harness's own
    // allocations do not interfere; the pool is process-global, so one test covers it.
    #[test]
    fn the_pool_serves_small_blocks_reuses_them_and_leaves_the_rest_to_the_heap() {
        let a = CountingAllocator;
        let small = Layout::from_size_align(48, 8).unwrap();
        let big = Layout::from_size_align(POOL_BLOCK_BYTES + 1, 8).unwrap();
        // SAFETY: valid layouts; every pointer is freed with the layout it was allocated with.
        unsafe {
            let before = counts();
            let early = a.alloc(small);
            assert!(!in_pool(early), "not armed yet: the heap");
            serve_small_blocks_from_pool();
            let first = a.alloc(small);
            assert!(in_pool(first));
            assert_eq!(first as usize % POOL_BLOCK_BYTES, 0);
            first.write_bytes(0xAB, 48);
            a.dealloc(first, small);
            // Freed and taken again: the same block, so a steady loop touches one cache line.
            let again = a.alloc_zeroed(small);
            assert_eq!(again, first);
            assert!((0..48).all(|i| *again.add(i) == 0));
            // Growing past a block moves it to the heap with its contents.
            again.write_bytes(7, 48);
            let grown = a.realloc(again, small, 200);
            assert!(!in_pool(grown));
            assert!((0..48).all(|i| *grown.add(i) == 7));
            a.dealloc(grown, Layout::from_size_align(200, 8).unwrap());
            let large = a.alloc(big);
            assert!(!in_pool(large));
            a.dealloc(large, big);
            // Every block taken: the next request goes to the heap, counted.
            let blocks: Vec<*mut u8> = (0..POOL_BLOCKS).map(|_| a.alloc(small)).collect();
            assert!(blocks.iter().all(|&b| in_pool(b)));
            let mut distinct = blocks.clone();
            distinct.sort();
            distinct.dedup();
            assert_eq!(distinct.len(), POOL_BLOCKS);
            let overflow = a.alloc(small);
            assert!(!in_pool(overflow));
            a.dealloc(overflow, small);
            for b in blocks {
                a.dealloc(b, small);
            }
            a.dealloc(early, small);
            let after = counts();
            // early, grown (realloc), large, overflow reached the heap; first, again and the
            // whole pool came from the pool.
            assert_eq!(after.heap - before.heap, 4);
            assert_eq!(after.pool - before.pool, 2 + POOL_BLOCKS as u64);
            assert_eq!(after.pool_high_water, POOL_BLOCKS as u64);
            assert_eq!(POOL_IN_USE.load(Ordering::Relaxed), 0);
        }
    }
}
