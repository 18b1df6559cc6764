//! Proof that plume-runtime builds and links with neither `std` nor `alloc`: a freestanding
//! `_start` that drives the public API (tables, B0, belief update, every heuristic) over static
//! storage, as firmware would. Never run; `nm` on the binary must list only memcpy-family
//! undefined symbols.

#![no_std]
#![no_main]

use core::hint::black_box;
use plume_runtime::case::Preset;
use plume_runtime::grid::Cell;
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{
    Greedy, Infotaxis, MeanDistance, MostLikelyState, Policy, RandomWalk, SpaceAwareInfotaxis,
};
use plume_runtime::prior::{InitialHits, initial_belief};
use plume_runtime::Real;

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
    let Ok(lik) = Likelihood::build_with_log(&case, table, logs) else { return 0 };
    let h0 = InitialHits::of(&case).sample(0.3);
    let Ok(mut b) = initial_belief(&case, &lik, h0, belief) else { return 0 };
    let mut moves = 0;
    {
        let Ok(mut infotaxis) = Infotaxis::new(lik, scratch) else { return 0 };
        for _ in 0..black_box(4) {
            let Ok(action) = infotaxis.choose(&b) else { return moves };
            let cell = case.grid().step_or_stay(b.agent(), action);
            let _ = b.observe(&lik, cell, black_box(0));
            moves += action.index();
        }
    }
    let Ok(mut sai) = SpaceAwareInfotaxis::new(lik, scratch) else { return 0 };
    moves += sai.choose(&b).map_or(0, |a| a.index());
    moves += Greedy.choose(&b).map_or(0, |a| a.index());
    moves += MeanDistance.choose(&b).map_or(0, |a| a.index());
    moves += MostLikelyState.choose(&b).map_or(0, |a| a.index());
    moves += RandomWalk::new(XorShift(black_box(7))).choose(&b).map_or(0, |a| a.index());
    moves += b.hit_probabilities(&lik, Cell::new(10, 9)).map_or(0, |p| (p[0].to_f64() > 0.5) as usize);
    moves += (b.entropy_bits().to_f64() > 1.0) as usize;
    moves
}

#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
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
