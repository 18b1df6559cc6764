//! Cells, actions and moves on the search grid.
//!
//! Cells are `(x, y)`, 0-based; `x` is the wind axis. Storage over cells is x-major:
//! cell `(x, y)` is at index `x * ny + y`. Actions follow the reference numbering:
//! `0 = x-1`, `1 = x+1`, `2 = y-1`, `3 = y+1`. A move off the grid leaves the agent in place
//! (and still costs a step); heuristics treat such a move as illegal.
//!
//! ```
//! use plume_runtime::grid::{Action, Cell, Grid};
//! let grid = Grid::new(19, 19).unwrap();
//! assert_eq!(grid.step(Cell::new(0, 5), Action::XMinus), None);
//! assert_eq!(grid.step(Cell::new(0, 5), Action::XPlus), Some(Cell::new(1, 5)));
//! assert_eq!(grid.index(Cell::new(1, 5)), 19 + 5);
//! ```

use core::fmt;

/// A grid cell, `x` along the wind, `y` across it.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Cell {
    /// Position along the wind axis, 0-based.
    pub x: u16,
    /// Position across the wind axis, 0-based.
    pub y: u16,
}

impl Cell {
    /// The cell `(x, y)`.
    pub const fn new(x: u16, y: u16) -> Self {
        Cell { x, y }
    }

    /// Manhattan distance to `other`.
    pub const fn manhattan(self, other: Cell) -> u32 {
        (self.x.abs_diff(other.x) as u32) + (self.y.abs_diff(other.y) as u32)
    }
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({}, {})", self.x, self.y)
    }
}

/// One of the four moves, numbered as in the reference implementation.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum Action {
    /// `x - 1` (upwind when the wind blows toward +x).
    XMinus = 0,
    /// `x + 1` (downwind).
    XPlus = 1,
    /// `y - 1`.
    YMinus = 2,
    /// `y + 1`.
    YPlus = 3,
}

impl Action {
    /// All actions in index order (the tie-breaking order).
    pub const ALL: [Action; 4] = [Action::XMinus, Action::XPlus, Action::YMinus, Action::YPlus];

    /// The action with this index, if any.
    pub const fn from_index(index: u8) -> Option<Action> {
        match index {
            0 => Some(Action::XMinus),
            1 => Some(Action::XPlus),
            2 => Some(Action::YMinus),
            3 => Some(Action::YPlus),
            _ => None,
        }
    }

    /// The index of this action (0..4).
    pub const fn index(self) -> usize {
        self as usize
    }

    /// This move seen in the grid flipped `y → -y`: `y - 1` and `y + 1` swap.
    pub const fn flipped_y(self) -> Action {
        match self {
            Action::YMinus => Action::YPlus,
            Action::YPlus => Action::YMinus,
            other => other,
        }
    }

    /// The displacement `(dx, dy)` of this move.
    pub const fn delta(self) -> (i32, i32) {
        match self {
            Action::XMinus => (-1, 0),
            Action::XPlus => (1, 0),
            Action::YMinus => (0, -1),
            Action::YPlus => (0, 1),
        }
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Action::XMinus => "x-1",
            Action::XPlus => "x+1",
            Action::YMinus => "y-1",
            Action::YPlus => "y+1",
        })
    }
}

/// An `nx` by `ny` grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Grid {
    nx: u16,
    ny: u16,
}

/// The largest grid side: offsets `2n - 1` must fit the likelihood table's indexing.
pub const MAX_SIDE: u16 = 4096;

impl Grid {
    /// A grid of `nx` by `ny` cells; `None` unless both sides are in `1..=MAX_SIDE` and the grid
    /// has at least two cells (a source cell other than the agent's).
    pub const fn new(nx: u16, ny: u16) -> Option<Self> {
        if nx == 0 || ny == 0 || nx > MAX_SIDE || ny > MAX_SIDE || (nx as u32) * (ny as u32) < 2 {
            None
        } else {
            Some(Grid { nx, ny })
        }
    }

    /// Cells along x.
    pub const fn nx(&self) -> u16 {
        self.nx
    }

    /// Cells along y.
    pub const fn ny(&self) -> u16 {
        self.ny
    }

    /// Number of cells, `nx * ny`: the length of a belief.
    pub const fn cells(&self) -> usize {
        self.nx as usize * self.ny as usize
    }

    /// Number of relative positions `(2nx - 1)(2ny - 1)`: the POMDP's state count.
    pub const fn offsets(&self) -> usize {
        (2 * self.nx as usize - 1) * (2 * self.ny as usize - 1)
    }

    /// True if `cell` lies on the grid.
    pub const fn contains(&self, cell: Cell) -> bool {
        cell.x < self.nx && cell.y < self.ny
    }

    /// Storage index of `cell` (x-major). The caller ensures `contains(cell)`.
    #[inline]
    pub const fn index(&self, cell: Cell) -> usize {
        cell.x as usize * self.ny as usize + cell.y as usize
    }

    /// The cell at storage index `index`.
    #[inline]
    pub const fn cell(&self, index: usize) -> Cell {
        Cell::new(
            (index / self.ny as usize) as u16,
            (index % self.ny as usize) as u16,
        )
    }

    /// The centre cell `(nx / 2, ny / 2)` (integer division), where isotropic searches start.
    pub const fn centre(&self) -> Cell {
        Cell::new(self.nx / 2, self.ny / 2)
    }

    /// The cell reached from `from` by `action`, or `None` if the move leaves the grid.
    #[inline]
    pub const fn step(&self, from: Cell, action: Action) -> Option<Cell> {
        match action {
            Action::XMinus if from.x > 0 => Some(Cell::new(from.x - 1, from.y)),
            Action::XPlus if from.x < self.nx - 1 => Some(Cell::new(from.x + 1, from.y)),
            Action::YMinus if from.y > 0 => Some(Cell::new(from.x, from.y - 1)),
            Action::YPlus if from.y < self.ny - 1 => Some(Cell::new(from.x, from.y + 1)),
            _ => None,
        }
    }

    /// Where the agent ends up after `action`: the next cell, or `from` for a move off the grid.
    #[inline]
    pub const fn step_or_stay(&self, from: Cell, action: Action) -> Cell {
        match self.step(from, action) {
            Some(cell) => cell,
            None => from,
        }
    }
}

/// A symmetry group of the search problem, acting on offsets `u = source - agent`.
///
/// Value networks may average their output over the copies of their input under such a group
/// (MODEL.md: the square's 8 elements on isotropic cases, the `y → -y` flip on windy ones).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Symmetry {
    /// The identity only.
    None,
    /// The identity and `y → -y` (every case: the wind blows along `x`).
    YFlip,
    /// The 8 rotations and reflections of a square (isotropic models on square grids).
    D4,
}

impl Symmetry {
    /// The number of group elements.
    pub const fn copies(self) -> usize {
        match self {
            Symmetry::None => 1,
            Symmetry::YFlip => 2,
            Symmetry::D4 => 8,
        }
    }

    /// Element `k` (`< copies()`) applied to the offset `(ux, uy)`; element 0 is the identity.
    ///
    /// For [`Symmetry::D4`], elements 4..8 swap the axes, so they keep offsets inside the
    /// `(2n-1)²` window only on square grids.
    #[inline]
    pub const fn apply(self, k: usize, ux: i32, uy: i32) -> (i32, i32) {
        let (ux, uy) = if k >= 4 { (uy, ux) } else { (ux, uy) };
        match self {
            Symmetry::None => (ux, uy),
            Symmetry::YFlip => {
                if k & 1 == 1 {
                    (ux, -uy)
                } else {
                    (ux, uy)
                }
            }
            Symmetry::D4 => {
                let ux = if k & 1 == 1 { -ux } else { ux };
                let uy = if k & 2 == 2 { -uy } else { uy };
                (ux, uy)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trips() {
        let grid = Grid::new(81, 41).unwrap();
        for i in 0..grid.cells() {
            assert_eq!(grid.index(grid.cell(i)), i);
        }
        assert_eq!(grid.offsets(), 13041);
    }

    #[test]
    fn moves_stop_at_edges() {
        let grid = Grid::new(3, 2).unwrap();
        assert_eq!(grid.step(Cell::new(2, 1), Action::XPlus), None);
        assert_eq!(grid.step(Cell::new(2, 1), Action::YPlus), None);
        assert_eq!(
            grid.step(Cell::new(2, 1), Action::YMinus),
            Some(Cell::new(2, 0))
        );
        assert_eq!(
            grid.step_or_stay(Cell::new(0, 0), Action::XMinus),
            Cell::new(0, 0)
        );
        // Off-grid input never overflows.
        let far = Cell::new(u16::MAX, u16::MAX);
        assert_eq!(grid.step(far, Action::XPlus), None);
        assert_eq!(grid.step(far, Action::YPlus), None);
    }

    #[test]
    fn symmetry_elements_are_distinct_and_close() {
        for group in [Symmetry::None, Symmetry::YFlip, Symmetry::D4] {
            let images: [(i32, i32); 8] =
                core::array::from_fn(|k| group.apply(k % group.copies(), 2, 1));
            for i in 0..group.copies() {
                for j in 0..i {
                    assert_ne!(images[i], images[j], "{group:?} elements {i} and {j}");
                }
                // Every image is a signed permutation of (2, 1).
                let (x, y) = images[i];
                assert!(matches!((x.abs(), y.abs()), (2, 1) | (1, 2)));
            }
            assert_eq!(group.apply(0, 2, 1), (2, 1));
        }
    }

    #[test]
    fn rejects_degenerate_grids() {
        assert!(Grid::new(1, 1).is_none());
        assert!(Grid::new(0, 5).is_none());
        assert!(Grid::new(1, 2).is_some());
    }
}
