//! Proof that plume-runtime builds and links with neither `std` nor `alloc`: a freestanding
//! `_start` that drives the public API (tables, B0, belief update, every heuristic, a policy
//! file) over fixed storage, as firmware would. Never run; `nm` on the binary must list only
//! memcpy-family undefined symbols.
//!
//! `firmware_loop` is the shape of a robot's main loop with a trained policy: the policy file
//! is in flash (`include_bytes!`), every buffer has a size fixed at compile time from the
//! policy's shape (`const fn`s of the runtime), and each step takes a hit count in and gives a
//! move out.

#![no_std]
#![no_main]

use core::hint::black_box;
use plume_runtime::Real;
use plume_runtime::case::Preset;
use plume_runtime::file::PolicyFile;
use plume_runtime::grid::Cell;
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{
    FilePolicy, Greedy, Infotaxis, MeanDistance, MostLikelyState, Policy, RandomWalk,
    SpaceAwareInfotaxis, value_network_scratch_len,
};
use plume_runtime::prior::{InitialHits, initial_belief};

const CELLS: usize = 19 * 19;
const TABLE: usize = Likelihood::<f32>::table_len_for(19, 19, 3);

/// A tiny deterministic generator standing in for a hardware RNG.
struct XorShift(u64);

impl rand_core::RngCore for XorShift {
    fn next_u32(&mut self) -> u32 {
        self.next_u64() as u32
    }
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn fill_bytes(&mut self, dest: &mut [u8]) {
        for b in dest {
            *b = self.next_u32() as u8;
        }
    }
}

fn search<T: Real>(table: &mut [T], logs: &mut [T], belief: &mut [T], scratch: &mut [T]) -> usize {
    let case = Preset::IsotropicSmall.case();
    let Ok(lik) = Likelihood::build_with_log(&case, table, logs) else {
        return 0;
    };
    let h0 = InitialHits::of(&case).sample(0.3);
    let Ok(mut b) = initial_belief(&case, &lik, h0, belief) else {
        return 0;
    };
    let mut moves = 0;
    {
        let Ok(mut infotaxis) = Infotaxis::new(lik, scratch) else {
            return 0;
        };
        for _ in 0..black_box(4) {
            let Ok(action) = infotaxis.choose(&b) else {
                return moves;
            };
            let cell = case.grid().step_or_stay(b.agent(), action);
            let _ = b.observe(&lik, cell, black_box(0));
            moves += action.index();
        }
    }
    let Ok(mut sai) = SpaceAwareInfotaxis::new(lik, scratch) else {
        return 0;
    };
    moves += sai.choose(&b).map_or(0, |a| a.index());
    moves += Greedy.choose(&b).map_or(0, |a| a.index());
    moves += MeanDistance.choose(&b).map_or(0, |a| a.index());
    moves += MostLikelyState.choose(&b).map_or(0, |a| a.index());
    moves += RandomWalk::new(XorShift(black_box(7)))
        .choose(&b)
        .map_or(0, |a| a.index());
    moves += b
        .hit_probabilities(&lik, Cell::new(10, 9))
        .map_or(0, |p| (p[0].to_f64() > 0.5) as usize);
    moves += (b.entropy_bits().to_f64() > 1.0) as usize;
    moves
}

/// OTTO's zoo network (19x19, 5 hit values, 3 x 128, D4 averaging), `i8` weights: 208 KB of
/// flash, read in place.
static POLICY: &[u8] = include_bytes!("../../../fixtures/policies/zoo_model_2_1_4-i8.plume");
const ZOO_CELLS: usize = 19 * 19;
const ZOO_TABLE: usize = Likelihood::<f32>::table_len_for(19, 19, 5);
/// Sized from the policy's shape: 19x19 cells, 5 hit values, 8 symmetric copies, 128 wide.
const ZOO_SCRATCH: usize = value_network_scratch_len(ZOO_CELLS, 5, 8, 128);

/// Stand-ins for the robot's drivers.
fn read_hits() -> usize {
    black_box(1)
}
fn source_reached() -> bool {
    black_box(false)
}
fn drive(action: plume_runtime::grid::Action) {
    black_box(action);
}

/// The robot's loop: validate the policy once, then hit in, move out.
fn firmware_loop(table: &mut [f32], belief: &mut [f32], scratch: &mut [f32]) -> usize {
    // A corrupt or foreign file stops here, with a typed error, before the robot moves.
    let Ok(file) = PolicyFile::parse(POLICY) else {
        return 0;
    };
    let case = *file.case();
    let Ok(lik) = Likelihood::build(&case, table) else {
        return 0;
    };
    let Ok(mut b) = initial_belief(&case, &lik, read_hits().max(1), belief) else {
        return 0;
    };
    if FilePolicy::<f32>::scratch_len(&file) > scratch.len() {
        return 0;
    }
    let Ok(mut policy) = FilePolicy::new(&file, lik, scratch) else {
        return 0;
    };
    let mut steps = 0;
    for _ in 0..black_box(case.t_max()) {
        let Ok(action) = policy.choose(&b) else { break };
        drive(action);
        steps += 1;
        if source_reached() {
            break;
        }
        let cell = case.grid().step_or_stay(b.agent(), action);
        // An impossible or out-of-range reading leaves the belief as it was.
        let _ = b.observe(&lik, cell, read_hits());
    }
    steps
}

#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    let mut zoo_table = [0.0f32; ZOO_TABLE];
    let mut zoo_belief = [0.0f32; ZOO_CELLS];
    let mut zoo_scratch = [0.0f32; ZOO_SCRATCH];
    black_box(firmware_loop(
        &mut zoo_table,
        &mut zoo_belief,
        &mut zoo_scratch,
    ));
    let mut t32 = [0.0f32; TABLE];
    let mut l32 = [0.0f32; TABLE];
    let mut b32 = [0.0f32; CELLS];
    let mut s32 = [0.0f32; CELLS];
    black_box(search::<f32>(&mut t32, &mut l32, &mut b32, &mut s32));
    let mut t64 = [0.0f64; TABLE];
    let mut l64 = [0.0f64; TABLE];
    let mut b64 = [0.0f64; CELLS];
    let mut s64 = [0.0f64; CELLS];
    black_box(search::<f64>(&mut t64, &mut l64, &mut b64, &mut s64));
    loop {}
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Precompiled `core` refers to this in debug builds; nothing unwinds here.
#[unsafe(no_mangle)]
pub extern "C" fn rust_eh_personality() {}
