//! The global allocator of every process of the stack: it counts the calls that reach the system
//! heap, and, once a process's loop has reached its steady state ([`serve_small_blocks_from_pool`],
//! after its first `STEADY_STATE_AFTER` cycles), serves blocks of up to 4 KiB from a fixed,
//! pre-reserved pool of three size classes instead of the system heap.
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

/// The size (and the largest alignment) of one block of the small class.
pub const POOL_BLOCK_BYTES: usize = 64;
/// Blocks of the small class (256 KiB).
pub const POOL_BLOCKS: usize = 4096;
/// The block sizes of the pool's classes, smallest first: 64 B (iceoryx2's per-sample control
/// block), 256 B and 4 KiB (what iceoryx2 builds when it reconnects a port to a restarted
/// publisher: names of 73 B, connection records of 122-220 B, one of 2880 B, measured in the
/// sim's steady state across an autopilot's and an MPC's restart).
pub const CLASS_BLOCK_BYTES: [usize; 3] = [POOL_BLOCK_BYTES, 256, 4096];
/// Blocks of each class (256 KiB, 128 KiB, 256 KiB).
pub const CLASS_BLOCKS: [usize; 3] = [POOL_BLOCKS, 512, 64];

/// One size class: a static array of blocks with a lock-free bitmap of those taken. `repr(C)`:
/// the blocks come first, at the (aligned) start of the class.
#[repr(C)]
struct Class<const BYTES: usize, const BLOCKS: usize, const WORDS: usize> {
    memory: UnsafeCell<[[u8; BYTES]; BLOCKS]>,
    /// Bit b of word w set: block 64 w + b is taken.
    used: [AtomicU64; WORDS],
    /// The word the last block came from (where a free one most likely is).
    hint: AtomicUsize,
}

// SAFETY: a block is handed to one owner at a time, by the atomic bitmap `used`.
unsafe impl<const BYTES: usize, const BLOCKS: usize, const WORDS: usize> Sync
    for Class<BYTES, BLOCKS, WORDS>
{
}

impl<const BYTES: usize, const BLOCKS: usize, const WORDS: usize> Class<BYTES, BLOCKS, WORDS> {
    const fn new() -> Self {
        Self {
            memory: UnsafeCell::new([[0; BYTES]; BLOCKS]),
            used: [const { AtomicU64::new(0) }; WORDS],
            hint: AtomicUsize::new(0),
        }
    }

    fn base(&self) -> usize {
        self.memory.get() as usize
    }

    fn holds(&self, ptr: *mut u8) -> bool {
        let p = ptr as usize;
        p >= self.base() && p < self.base() + BLOCKS * BYTES
    }

    /// A free block, if one is.
    fn take(&self) -> Option<*mut u8> {
        let hint = self.hint.load(Ordering::Relaxed);
        for offset in 0..WORDS {
            let w = (hint + offset) % WORDS;
            let mut current = self.used[w].load(Ordering::Relaxed);
            while current != u64::MAX {
                let bit = (!current).trailing_zeros() as usize;
                match self.used[w].compare_exchange_weak(
                    current,
                    current | (1 << bit),
                    Ordering::Acquire,
                    Ordering::Relaxed,
                ) {
                    Ok(_) => {
                        self.hint.store(w, Ordering::Relaxed);
                        return Some((self.base() + (w * 64 + bit) * BYTES) as *mut u8);
                    }
                    Err(now) => current = now,
                }
            }
        }
        None
    }

    /// Gives block `ptr` (one of this class's) back.
    fn give_back(&self, ptr: *mut u8) {
        let index = (ptr as usize - self.base()) / BYTES;
        self.used[index / 64].fetch_and(!(1 << (index % 64)), Ordering::Release);
    }
}

// Aligned to its block size, so every block is aligned to its size (up to a page).
#[repr(C, align(64))]
struct SmallClass(Class<64, POOL_BLOCKS, { POOL_BLOCKS / 64 }>);
#[repr(C, align(256))]
struct MediumClass(Class<256, 512, 8>);
#[repr(C, align(4096))]
struct LargeClass(Class<4096, 64, 1>);

static SMALL: SmallClass = SmallClass(Class::new());
static MEDIUM: MediumClass = MediumClass(Class::new());
static LARGE: LargeClass = LargeClass(Class::new());

static ARMED: AtomicBool = AtomicBool::new(false);
static HEAP_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_IN_USE: AtomicU64 = AtomicU64::new(0);
static POOL_HIGH_WATER: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting its calls, with the block pool in front of it once armed.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAllocator;

fn in_pool(ptr: *mut u8) -> bool {
    SMALL.0.holds(ptr) || MEDIUM.0.holds(ptr) || LARGE.0.holds(ptr)
}

/// A free block for `layout` from the smallest class it fits, if the pool is armed and one is
/// free (a full class does not spill into the next: its requests go to the heap, counted).
fn take_block(layout: Layout) -> Option<*mut u8> {
    if !ARMED.load(Ordering::Relaxed) {
        return None;
    }
    let size = layout.size().max(layout.align());
    let block = if size <= CLASS_BLOCK_BYTES[0] {
        SMALL.0.take()
    } else if size <= CLASS_BLOCK_BYTES[1] {
        MEDIUM.0.take()
    } else if size <= CLASS_BLOCK_BYTES[2] {
        LARGE.0.take()
    } else {
        None
    }?;
    POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let in_use = POOL_IN_USE.fetch_add(1, Ordering::Relaxed) + 1;
    POOL_HIGH_WATER.fetch_max(in_use, Ordering::Relaxed);
    Some(block)
}

/// Gives a pool block back.
fn return_block(ptr: *mut u8) {
    if SMALL.0.holds(ptr) {
        SMALL.0.give_back(ptr);
    } else if MEDIUM.0.holds(ptr) {
        MEDIUM.0.give_back(ptr);
    } else {
        LARGE.0.give_back(ptr);
    }
    POOL_IN_USE.fetch_sub(1, Ordering::Relaxed);
}

/// The size of the block `ptr` (a pool block) lives in.
fn block_bytes(ptr: *mut u8) -> usize {
    if SMALL.0.holds(ptr) {
        CLASS_BLOCK_BYTES[0]
    } else if MEDIUM.0.holds(ptr) {
        CLASS_BLOCK_BYTES[1]
    } else {
        CLASS_BLOCK_BYTES[2]
    }
}

// SAFETY: a pool block is its class's size long, aligned to that size, and owned by one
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
        // Still fits its block: nothing moves.
        if new_size.max(layout.align()) <= block_bytes(ptr) {
            return ptr;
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

/// From now on, blocks of up to 4 KiB come from the pool's classes (the executor calls this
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
        let big = Layout::from_size_align(CLASS_BLOCK_BYTES[2] + 1, 8).unwrap();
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
            // Growing within its block keeps it; past it, it moves to the next class with its
            // contents, and past the largest to the heap.
            again.write_bytes(7, 48);
            assert_eq!(a.realloc(again, small, 60), again);
            let grown = a.realloc(again, small, 200);
            assert!(in_pool(grown) && grown != again);
            assert_eq!(grown as usize % 256, 0);
            assert!((0..48).all(|i| *grown.add(i) == 7));
            let huge = a.realloc(grown, Layout::from_size_align(200, 8).unwrap(), 5000);
            assert!(!in_pool(huge));
            assert!((0..48).all(|i| *huge.add(i) == 7));
            a.dealloc(huge, Layout::from_size_align(5000, 8).unwrap());
            // What iceoryx2 builds on a reconnect (73 to 2880 bytes) comes from the pool too.
            for size in [73, 220, 2880] {
                let l = Layout::from_size_align(size, 8).unwrap();
                let b = a.alloc(l);
                assert!(in_pool(b), "{size} bytes");
                a.dealloc(b, l);
            }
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
            // early, huge (realloc), large, overflow reached the heap; first, again, grown, the
            // three reconnect sizes and the whole small class came from the pool.
            assert_eq!(after.heap - before.heap, 4);
            assert_eq!(after.pool - before.pool, 6 + POOL_BLOCKS as u64);
            assert_eq!(after.pool_high_water, POOL_BLOCKS as u64);
            assert_eq!(POOL_IN_USE.load(Ordering::Relaxed), 0);
        }
    }
}
