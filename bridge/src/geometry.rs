//! The search grid in the robot's map frame: cell `(x, y)` has its centre at
//! `origin + R(yaw) (x·cell_size, y·cell_size)`; a pose belongs to the cell whose centre is
//! nearest (each cell is a `cell_size` square around its centre).

use nalgebra::{Isometry2, Point2, Vector2};
use plume_runtime::grid::{Action, Cell, Grid};
use serde::{Deserialize, Serialize};

use crate::msgs::{Pose, Quaternion, Vector3};

/// Where the grid lies in the map frame (metres, radians).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GridFrame {
    /// Side of a cell, m.
    pub cell_size_m: f64,
    /// Map x of cell (0, 0)'s centre, m.
    pub origin_x_m: f64,
    /// Map y of cell (0, 0)'s centre, m.
    pub origin_y_m: f64,
    /// Angle of the grid's x axis from the map's, rad.
    pub yaw_rad: f64,
}

impl Default for GridFrame {
    fn default() -> Self {
        GridFrame {
            cell_size_m: 1.0,
            origin_x_m: 0.0,
            origin_y_m: 0.0,
            yaw_rad: 0.0,
        }
    }
}

impl GridFrame {
    /// Checks the parameters.
    pub fn validate(&self) -> crate::error::Result<()> {
        crate::error::ensure!(
            self.cell_size_m.is_finite() && self.cell_size_m > 0.0,
            "cell size must be > 0 m"
        );
        crate::error::ensure!(
            self.origin_x_m.is_finite() && self.origin_y_m.is_finite() && self.yaw_rad.is_finite(),
            "grid origin and yaw must be finite"
        );
        Ok(())
    }

    fn isometry(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.origin_x_m, self.origin_y_m), self.yaw_rad)
    }

    /// The map position of `cell`'s centre.
    pub fn centre(&self, cell: Cell) -> (f64, f64) {
        let p = self.isometry()
            * Point2::new(
                f64::from(cell.x) * self.cell_size_m,
                f64::from(cell.y) * self.cell_size_m,
            );
        (p.x, p.y)
    }

    /// The cell of `grid` holding the map point `(x, y)`, `None` off the grid or non-finite.
    pub fn cell_of(&self, grid: Grid, x: f64, y: f64) -> Option<Cell> {
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let local = self.isometry().inverse() * Point2::new(x, y);
        let (gx, gy) = (
            (local.x / self.cell_size_m).round(),
            (local.y / self.cell_size_m).round(),
        );
        if gx < 0.0 || gy < 0.0 || gx >= f64::from(grid.nx()) || gy >= f64::from(grid.ny()) {
            return None;
        }
        Some(Cell::new(gx as u16, gy as u16))
    }

    /// The pose of the grid's outer corner (cell (0, 0)'s low corner), facing along the grid's
    /// x axis: a map's origin, as `nav_msgs/MapMetaData` has it.
    pub fn corner_pose(&self) -> Pose {
        let half = self.cell_size_m / 2.0;
        let p = self.isometry() * Point2::new(-half, -half);
        Pose {
            position: crate::msgs::Point {
                x: p.x,
                y: p.y,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(self.yaw_rad),
        }
    }

    /// The pose at `cell`'s centre, facing along the grid's x axis.
    pub fn pose(&self, cell: Cell) -> Pose {
        let (x, y) = self.centre(cell);
        Pose {
            position: crate::msgs::Point { x, y, z: 0.0 },
            orientation: Quaternion::from_yaw(self.yaw_rad),
        }
    }

    /// The twist velocity of a move at `speed` m/s, in the grid's axes: the body frame of a
    /// holonomic base whose heading is the grid's x axis (`cmd_vel` is in the body frame).
    pub fn velocity(&self, action: Action, speed: f64) -> Vector3 {
        let (dx, dy) = action.delta();
        Vector3 {
            x: f64::from(dx) * speed,
            y: f64::from(dy) * speed,
            z: 0.0,
        }
    }

    /// A body-frame velocity (grid axes) in the map frame.
    pub fn to_map(&self, v: &Vector3) -> (f64, f64) {
        let m = self.isometry().rotation * Vector2::new(v.x, v.y);
        (m.x, m.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The heading (yaw, rad) of a quaternion, for checks on poses.
    fn yaw_of(q: &Quaternion) -> f64 {
        let siny = 2.0 * (q.w * q.z + q.x * q.y);
        let cosy = 1.0 - 2.0 * (q.y * q.y + q.z * q.z);
        siny.atan2(cosy)
    }

    #[test]
    fn cells_and_map_points_agree_under_a_rotated_grid() {
        let grid = Grid::new(19, 19).unwrap();
        let frame = GridFrame {
            cell_size_m: 0.5,
            origin_x_m: 2.0,
            origin_y_m: -1.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        let cell = Cell::new(3, 7);
        let (x, y) = frame.centre(cell);
        // Grid x points along map y: (3, 7) * 0.5 rotated by 90 degrees is (-3.5, 1.5).
        assert!((x - (2.0 - 3.5)).abs() < 1e-12 && (y - (-1.0 + 1.5)).abs() < 1e-12);
        assert_eq!(frame.cell_of(grid, x + 0.2, y - 0.2), Some(cell));
        assert_eq!(frame.cell_of(grid, 100.0, 0.0), None);
        assert_eq!(frame.cell_of(grid, f64::NAN, 0.0), None);
        // The twist is in the grid's axes; in the map, grid +x is map +y.
        let v = frame.velocity(Action::XPlus, 2.0);
        assert_eq!((v.x, v.y), (2.0, 0.0));
        let (mx, my) = frame.to_map(&v);
        assert!(mx.abs() < 1e-12 && (my - 2.0).abs() < 1e-12);
        assert!((yaw_of(&frame.pose(cell).orientation) - frame.yaw_rad).abs() < 1e-12);
        // The corner is half a cell back along both grid axes from cell (0, 0)'s centre:
        // (-0.25, -0.25) rotated by 90 degrees is (0.25, -0.25).
        let corner = frame.corner_pose().position;
        assert!((corner.x - 2.25).abs() < 1e-12 && (corner.y + 1.25).abs() < 1e-12);
    }
}
