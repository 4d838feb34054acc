//! The native engine allocates nothing per call: a global allocator that counts this thread's
//! allocations sees none during `infer_into` once the buffers exist, on every instruction set.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;

use terrain_inference::native::Isa;
use terrain_inference::{Engine, EngineChoice, TerrainModel};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a const-initialised thread local
// without a destructor, which allocation may touch.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn an_inference_call_allocates_nothing() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/haptr2-light.onnx");
    for batch in [1, 4] {
        let model = TerrainModel::load_with(&path, batch, EngineChoice::Native).unwrap();
        assert_eq!(model.engine(), Engine::Native);
        let mut buffers = model.buffers();
        let windows: Vec<f32> = (0..model.input_len())
            .map(|i| (i % 97) as f32 * 0.3 - 10.0)
            .collect();
        for _ in 0..3 {
            let count = allocations_during(|| {
                std::hint::black_box(model.infer_into(&windows, &mut buffers).unwrap());
            });
            assert_eq!(count, 0, "batch {batch}: {count} allocations in one call");
        }
        // The convenience call allocates its results, and the counter sees it.
        assert!(allocations_during(|| drop(model.infer(&windows).unwrap())) > 0);

        let portable = model.native().unwrap().clone().with_isa(Isa::Portable);
        let mut scratch = portable.scratch();
        let (mut probabilities, mut weights) = (vec![0f32; 8], vec![0f32; 320]);
        let window = &windows[..160 * 6];
        let count =
            allocations_during(|| portable.run(window, &mut scratch, &mut probabilities, &mut weights));
        assert_eq!(count, 0, "the portable path allocated {count} times");
    }
}
