//! A case as a Cassandra `.pomdp` file, the input of point-based solvers such as APPL SARSOP.
//!
//! The solver sees the POMDP of the paper (section 2): the state is the relative position
//! `d = agent - source`, a move shifts `d`, and `d = 0` is the terminal "found" state. Every
//! probability in the file comes from the runtime's model ([`Likelihood`], [`prior`]); nothing
//! here re-derives the hit model.
//!
//! # Conventions of the file
//! - **States**: `(2nx-1)(2ny-1)` of them. State `k = kx (2ny-1) + ky` with
//!   `kx = dx mod (2nx-1)` and `ky = dy mod (2ny-1)` (non-negative remainders), so
//!   [`FOUND_STATE`]` = 0` is `d = 0`. This is the storage order of OTTO's alpha vectors (its
//!   `AlphaVecPolicy` pads the belief to `(2nx-1, 2ny-1)`, flips it and rolls it by
//!   `1 + agent`, which puts source `s` at `(a - s) mod (2n-1)`) and of the `.pomdp` files of
//!   the paper's authors. [`solver_state`] and [`agent_centred_index`] convert to and from
//!   plume's agent-centred layout (the value-network input of `MODEL.md`).
//! - **Actions**: `actions: 4`, numbered as plume's [`Action`]s: `0 = x-1`, `1 = x+1`,
//!   `2 = y-1`, `3 = y+1`. A `.policy` solved from this file therefore needs no action remapping.
//! - **Observations**: `H + 1` of them: `0..H-1` are the hit counts, the last one, `H`
//!   ([`found_observation`]), is "found". Entering `d = 0` gives "found" with probability 1;
//!   entering any other `d` gives `h` with the runtime's `Pr(h | d)`.
//! - **Rewards**: `-1` for every action from every state but the found one, where it is 0; the
//!   found state is absorbing. The discounted value of a belief is then minus the expected
//!   discounted number of steps, comparable with a value network's output at `discount: 1`.
//! - **Start**: `b0` of the most likely initial hit ([`solver_initial_hits`]: `h0 = 1` on every
//!   preset, the paper's choice for SARSOP, which takes a single initial belief).
//! - **Edge of the relative domain**: a move that would take `|dx|` past `nx - 1` (or `|dy|`
//!   past `ny - 1`) leaves `d` unchanged. `dx = nx - 1` means that the agent is on the last
//!   column and the source on the first, so such a move is a move off the grid, which plume's
//!   dynamics (and the paper's) answer by staying put.
//!
//! # What the authors' converter does, and where this file differs
//! The paper ran R. Heinonen's SARSOP fork (`rheinonen/sarsop`). His `make_pomdp_file.py`
//! (`rheinonen/OlfactorySearch`) writes such inputs, `rheinonen/PerseusPOMDP` holds
//! `2dsearch_19x19.pomdp`, and `otto-benchmark/converter-pbvi-to-otto` brings the solved
//! policies into OTTO (its `environment.py` is only a stub for unpickling; `convert_sarsop_file.py`
//! keeps each vector as its `(2nx-1, 2ny-1)` array and renumbers the actions). Read there:
//! - the same state ordering (`np.arange(S).reshape(2nx-1, 2ny-1)` indexed with negative
//!   offsets) and the same `b0(h0 = 1)` start, mapped by the same pad/flip/roll;
//! - "found" as the last observation, the found state absorbing with reward 0, the observation
//!   probabilities action-independent (`O: * : s'` rows);
//! - actions declared as `east west north south` (`+x, -x, +y, -y`); the converter maps them
//!   to OTTO's numbers (`1, 0, 3, 2`). Here the file uses plume's (= OTTO's) numbers directly.
//!   A `.policy` solved from one of the authors' files needs that swap (`0 <-> 1`, `2 <-> 3`).
//! - a reward of `+1` on the step that enters the source and 0 otherwise. Here it is `-1` per
//!   step. For `discount < 1` the two are the same problem: with `T` steps to the source the
//!   returns are `γ^(T-1)` and `-(1 - γ^T)/(1 - γ)`, both increasing affine functions of `γ^T`,
//!   so they have the same optimal policies. Only `-1` per step means anything at
//!   `discount: 1`, and its values are directly (minus) search times.
//! - **the edge rule**: their transitions wrap around (`dx = nx - 1` plus one becomes
//!   `dx = -(nx - 1)`): the source would jump from one side of the agent to the other. That
//!   is never what happens on the grid, whereas staying put is exactly what happens to the
//!   states on the edge (see above), so this file keeps `d` unchanged there. Away from the
//!   edge both rules shift `d` even when the agent is against a wall (a relative state does
//!   not know where the walls are); that approximation is the paper's and is kept.
//!
//! # Syntax and size
//! Both of APPL's parsers read the file: the full Cassandra one (`pomdpsol F`) and the fast,
//! "very picky" one (`pomdpsol --fast F`, much less memory and time on large cases), which
//! takes each statement on one line with explicit numbers: `start:` and its `S` numbers on one
//! line, `T: a : s : s' p`, `O: a : s' : o p` and `R: a : s : * : * r`, nothing else. So every
//! transition and every non-zero observation probability is its own line, for each action,
//! and the reward is one line per action and non-found state. Probabilities are printed as the
//! shortest decimal that reads back as the same `f64`, always with a decimal point (`5.0e-1`),
//! so that Cassandra's lexer reads them as floats. `isotropic-small` (1369 states) takes
//! about 800 kB.

use std::io::{BufWriter, Write};

use crate::error::{Context, Result, bail, ensure};
use plume_runtime::case::Case;
use plume_runtime::grid::{Action, Cell, Grid};
use plume_runtime::model::{Likelihood, MAX_HIT_VALUES};
use plume_runtime::prior::{self, InitialHits};

/// The terminal state, `d = agent - source = 0`.
pub const FOUND_STATE: usize = 0;

/// Widths `(2nx - 1, 2ny - 1)` of the relative domain, as `i64` for signed arithmetic.
fn relative_widths(grid: Grid) -> (i64, i64) {
    (2 * i64::from(grid.nx()) - 1, 2 * i64::from(grid.ny()) - 1)
}

/// The solver state of the relative position `d = (dx, dy)`, or `None` outside
/// `|dx| <= nx - 1, |dy| <= ny - 1`.
pub fn solver_state_of_offset(grid: Grid, dx: i64, dy: i64) -> Option<usize> {
    let (nx, ny) = (i64::from(grid.nx()), i64::from(grid.ny()));
    if dx.abs() > nx - 1 || dy.abs() > ny - 1 {
        return None;
    }
    let (wx, wy) = relative_widths(grid);
    usize::try_from(dx.rem_euclid(wx) * wy + dy.rem_euclid(wy)).ok()
}

/// The relative position `d = agent - source` of solver state `state`.
///
/// # Panics
/// If `state >= grid.offsets()` (not a state of this grid).
pub fn solver_state_offset(grid: Grid, state: usize) -> (i64, i64) {
    assert!(
        state < grid.offsets(),
        "solver state {state} out of range for a {}x{} grid",
        grid.nx(),
        grid.ny()
    );
    let (wx, wy) = relative_widths(grid);
    let (kx, ky) = (state as i64 / wy, state as i64 % wy);
    // Remainders above n - 1 stand for the negative offsets k - (2n - 1).
    let signed = |k: i64, width: i64| if k <= width / 2 { k } else { k - width };
    (signed(kx, wx), signed(ky, wy))
}

/// The solver state of an entry of plume's agent-centred layout.
///
/// The agent-centred layout (the value network's input, `MODEL.md`) puts source `s` seen from
/// agent `a` at `(nx-1 + sx-ax) (2ny-1) + (ny-1 + sy-ay)`, x-major: the centre entry is the
/// agent's own cell. The solver puts it at `((ax-sx) mod (2nx-1)) (2ny-1) + (ay-sy) mod (2ny-1)`.
/// So the centre maps to [`FOUND_STATE`], and both layouts hold one entry per relative position.
///
/// # Panics
/// If `agent_centred_index >= grid.offsets()`.
pub fn solver_state(case_grid: Grid, agent_centred_index: usize) -> usize {
    assert!(
        agent_centred_index < case_grid.offsets(),
        "agent-centred index {agent_centred_index} out of range for a {}x{} grid",
        case_grid.nx(),
        case_grid.ny()
    );
    let (nx, ny) = (i64::from(case_grid.nx()), i64::from(case_grid.ny()));
    let (_, wy) = relative_widths(case_grid);
    let (ix, iy) = (
        agent_centred_index as i64 / wy,
        agent_centred_index as i64 % wy,
    );
    // ix = nx-1 + (sx - ax) = nx-1 - dx.
    solver_state_of_offset(case_grid, nx - 1 - ix, ny - 1 - iy)
        .expect("an agent-centred index is a relative position of the grid")
}

/// The agent-centred index of solver state `solver_state`: the inverse of [`solver_state`].
///
/// # Panics
/// If `solver_state >= grid.offsets()`.
pub fn agent_centred_index(case_grid: Grid, solver_state: usize) -> usize {
    let (dx, dy) = solver_state_offset(case_grid, solver_state);
    let (nx, ny) = (i64::from(case_grid.nx()), i64::from(case_grid.ny()));
    let (_, wy) = relative_widths(case_grid);
    ((nx - 1 - dx) * wy + (ny - 1 - dy)) as usize
}

/// The solver state of the source cell `source` seen from `agent` (both on the grid).
pub fn solver_state_of_cells(grid: Grid, agent: Cell, source: Cell) -> usize {
    let dx = i64::from(agent.x) - i64::from(source.x);
    let dy = i64::from(agent.y) - i64::from(source.y);
    solver_state_of_offset(grid, dx, dy).expect("two cells of the grid are a relative position")
}

/// Where `action` takes solver state `state`: `d` shifted by the move, unchanged at the edge of
/// the relative domain (see the module docs), and the found state stays found.
pub fn solver_successor(grid: Grid, state: usize, action: Action) -> usize {
    if state == FOUND_STATE {
        return FOUND_STATE;
    }
    let (dx, dy) = solver_state_offset(grid, state);
    let (mx, my) = action.delta();
    solver_state_of_offset(grid, dx + i64::from(mx), dy + i64::from(my)).unwrap_or(state)
}

/// The observation index of "found": the last one, after the hit counts `0..H`.
pub fn found_observation(case: &Case) -> usize {
    case.hit_values()
}

/// The initial hit whose `b0` is the file's start belief: the most likely one (the smallest on
/// a tie); `h0 = 1` on every preset.
pub fn solver_initial_hits(case: &Case) -> usize {
    let mut best = (1, f64::NEG_INFINITY);
    for (hits, probability) in InitialHits::of(case).iter() {
        if probability > best.1 {
            best = (hits, probability);
        }
    }
    best.0
}

/// A probability as Cassandra's lexer reads it back exactly: `0`, `1`, or the shortest
/// round-trip decimal in exponent form with a decimal point (`5.0e-1`, not `5e-1`, which some
/// lexers split into an integer and a name).
fn probability_token(p: f64) -> String {
    if p == 0.0 {
        return "0".to_owned();
    }
    if p == 1.0 {
        return "1".to_owned();
    }
    let text = format!("{p:e}");
    match text.split_once('e') {
        Some((mantissa, exponent)) if !mantissa.contains('.') => {
            format!("{mantissa}.0e{exponent}")
        }
        _ => text,
    }
}

/// Writes `case` as a Cassandra `.pomdp` file with discount `discount` (in `(0, 1]`).
///
/// See the module docs for the conventions. The file is written through a buffer; `out` is
/// flushed at the end.
pub fn write_pomdp(case: &Case, discount: f64, out: &mut impl Write) -> Result<()> {
    ensure!(
        discount.is_finite() && discount > 0.0 && discount <= 1.0,
        "discount must be in (0, 1], got {discount}"
    );
    let grid = case.grid();
    let states = grid.offsets();
    let hit_values = case.hit_values();

    let mut table = vec![0.0f64; Likelihood::<f64>::table_len(case)];
    let lik = Likelihood::build(case, &mut table).context("tabulating the likelihood")?;

    let h0 = solver_initial_hits(case);
    let mut storage = vec![0.0f64; grid.cells()];
    let b0 = prior::initial_belief(case, &lik, h0, &mut storage)
        .with_context(|| format!("building b0 with h0 = {h0}"))?;
    let mut start = vec![0.0f64; states];
    for (index, &p) in b0.probabilities().iter().enumerate() {
        start[solver_state_of_cells(grid, case.start(), grid.cell(index))] = p;
    }

    let mut w = BufWriter::new(out);
    writeln!(
        w,
        "# plume: olfactory-search POMDP, {}x{} grid, start {}, {:?}, {hit_values} hit values",
        grid.nx(),
        grid.ny(),
        case.start(),
        case.hit_model(),
    )?;
    writeln!(
        w,
        "# states: d = agent - source, k = (dx mod {wx}) * {wy} + (dy mod {wy}); state 0 = found \
         (absorbing); moves past the edge of the relative domain leave d unchanged",
        wx = 2 * usize::from(grid.nx()) - 1,
        wy = 2 * usize::from(grid.ny()) - 1,
    )?;
    writeln!(w, "# actions: 0 = x-1, 1 = x+1, 2 = y-1, 3 = y+1")?;
    writeln!(
        w,
        "# observations: 0..{} = hits, {hit_values} = found; start: b0 with h0 = {h0}; \
         reward -1 per step",
        hit_values - 1
    )?;
    writeln!(w, "discount: {discount}")?;
    writeln!(w, "values: reward")?;
    writeln!(w, "states: {states}")?;
    writeln!(w, "actions: {}", Action::ALL.len())?;
    writeln!(w, "observations: {}", hit_values + 1)?;

    // Every statement on one line and with explicit numbers, no `*` but the reward's
    // end-state and observation: the restricted syntax of APPL's fast parser (`pomdpsol
    // --fast`), which the full Cassandra parser reads too.
    let tokens: Vec<String> = start.iter().map(|&p| probability_token(p)).collect();
    writeln!(w, "start: {}", tokens.join(" "))?;

    for state in 0..states {
        for action in Action::ALL {
            let next = solver_successor(grid, state, action);
            writeln!(w, "T: {} : {state} : {next} 1", action.index())?;
        }
    }

    // The found observation is certain on entering d = 0 and impossible elsewhere; the
    // observation probabilities are the same for every action, so each row is written once
    // per action. Zero entries are left out (0 is the default).
    let found = found_observation(case);
    for state in 0..states {
        let mut row = [0.0; MAX_HIT_VALUES + 1];
        if state == FOUND_STATE {
            row[found] = 1.0;
        } else {
            let (dx, dy) = solver_state_offset(grid, state);
            // Any agent and source on the grid with agent - source = d.
            let agent = Cell::new(dx.max(0) as u16, dy.max(0) as u16);
            let source = Cell::new(
                (i64::from(agent.x) - dx) as u16,
                (i64::from(agent.y) - dy) as u16,
            );
            let Some(pr) = lik.hit_probabilities(agent, source) else {
                bail!("no likelihood for d = ({dx}, {dy})");
            };
            row[..hit_values].copy_from_slice(&pr[..hit_values]);
        }
        for action in Action::ALL {
            for (o, &p) in row[..=hit_values].iter().enumerate() {
                if p != 0.0 {
                    let p = probability_token(p);
                    writeln!(w, "O: {} : {state} : {o} {p}", action.index())?;
                }
            }
        }
    }

    // -1 per step from every state but the found one (0 is the default).
    for state in (0..states).filter(|&s| s != FOUND_STATE) {
        for action in Action::ALL {
            writeln!(w, "R: {} : {state} : * : * -1", action.index())?;
        }
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probability_tokens_read_back_exactly() {
        for p in [
            0.5,
            1e-5,
            0.5447600431114631,
            2.2316116216771734e-07,
            5e-324,
        ] {
            let token = probability_token(p);
            assert!(token.contains('.'), "{token}");
            assert_eq!(token.parse::<f64>().unwrap(), p);
        }
        assert_eq!(probability_token(0.0), "0");
        assert_eq!(probability_token(1.0), "1");
        assert_eq!(probability_token(0.5), "5.0e-1");
    }

    #[test]
    fn offsets_round_trip() {
        let grid = Grid::new(5, 3).unwrap();
        for state in 0..grid.offsets() {
            let (dx, dy) = solver_state_offset(grid, state);
            assert_eq!(solver_state_of_offset(grid, dx, dy), Some(state));
            assert_eq!(solver_state(grid, agent_centred_index(grid, state)), state);
        }
        assert_eq!(solver_state_of_offset(grid, 5, 0), None);
        assert_eq!(solver_state_of_offset(grid, -1, -1), Some(8 * 5 + 4));
    }
}
