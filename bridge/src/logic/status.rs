//! What the bridge reports: the `DiagnosticStatus` heartbeat and the belief as an
//! `OccupancyGrid`.

use super::*;

impl Bridge {
    pub(super) fn header(&self, t: u64) -> Header {
        Header {
            stamp: Time::from_nanos(t),
            frame_id: self.config.map_frame.clone(),
        }
    }

    pub(super) fn state_name(&self) -> &'static str {
        match (&self.end, self.stalled_since, &self.phase) {
            (Some(End::Found { .. }), ..) => "found",
            (Some(End::GaveUp { .. }), ..) => "gave_up",
            (None, Some(_), _) => "stalled",
            (None, None, Phase::Moving(_)) => "moving",
            (None, None, _) if self.agent.is_none() => "waiting_for_pose",
            (None, None, _) if self.last_sensor_ns.is_none() => "waiting_for_sensor",
            (None, None, _) if self.belief.is_none() => "waiting_for_detection",
            _ => "sniffing",
        }
    }

    /// Entropy (bits) and the largest probability of the belief, from the runtime.
    pub(super) fn belief_figures(&mut self) -> (f64, f64) {
        let Some(belief) = self.belief.as_mut() else {
            return (f64::NAN, f64::NAN);
        };
        let view = belief.view();
        (view.entropy_bits(), view.p_end(view.most_likely_cell()))
    }

    pub(super) fn push_status(&mut self, t: u64, out: &mut Vec<Emitted>) {
        let state = self.state_name();
        let (entropy, p_max) = self.belief_figures();
        let level = match (state, self.notice.as_ref().map(|n| n.0)) {
            ("gave_up", _) => DiagnosticStatus::ERROR,
            ("stalled", _) | (_, Some(Severity::Warn)) => DiagnosticStatus::WARN,
            _ => DiagnosticStatus::OK,
        };
        let c = &self.counters;
        let cell = self
            .agent
            .map_or_else(|| "unknown".to_owned(), |c| c.to_string());
        let values = [
            ("state", state.to_owned()),
            ("step", self.step.to_string()),
            ("cell", cell),
            (
                "last_hits",
                self.last_hits.map_or_else(String::new, |h| h.to_string()),
            ),
            ("total_hits", self.total_hits.to_string()),
            ("entropy_bits", format!("{entropy:.6}")),
            ("p_max", format!("{p_max:.6}")),
            ("p_found_next_step", format!("{:.6}", self.p_next)),
            ("readings_accepted", c.accepted.to_string()),
            ("readings_ignored", c.ignored.to_string()),
            ("rejected_non_finite", c.non_finite.to_string()),
            ("rejected_implausible", c.implausible.to_string()),
            ("rejected_negative", c.negative.to_string()),
            ("rejected_units", c.units.to_string()),
            ("rejected_calibration", c.calibration.to_string()),
            ("rejected_stamp_backwards", c.stamp_backwards.to_string()),
            ("rejected_wrong_frame", c.wrong_frame.to_string()),
            ("rejected_pose", c.pose_rejected.to_string()),
            ("malformed", c.malformed.to_string()),
            ("impossible_observations", c.impossible.to_string()),
            ("stalls", c.stalls.to_string()),
            (
                "windows_without_detection",
                self.windows_without_detection.to_string(),
            ),
        ];
        let message = self
            .notice
            .take()
            .map_or_else(|| state.replace('_', " "), |(_, text)| text);
        emit(
            out,
            t,
            Output::Status(DiagnosticStatus {
                level,
                name: "plume".to_owned(),
                message,
                hardware_id: String::new(),
                values: values
                    .into_iter()
                    .map(|(k, v)| KeyValue {
                        key: k.to_owned(),
                        value: v,
                    })
                    .collect(),
            }),
        );
    }

    pub(super) fn push_belief(&self, t: u64, out: &mut Vec<Emitted>) {
        let Some(b) = self.belief.as_ref().map(KeptBelief::probabilities) else {
            return;
        };
        let grid = self.case.grid();
        let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
        let max = b.iter().copied().fold(0.0, f64::max);
        let scale = if max > 0.0 { 100.0 / max } else { 0.0 };
        // OccupancyGrid is row-major with x fastest; the runtime stores x-major.
        let mut data = vec![0i8; nx * ny];
        for x in 0..nx {
            for y in 0..ny {
                data[y * nx + x] = (b[x * ny + y] * scale).round().clamp(0.0, 100.0) as i8;
            }
        }
        let frame = &self.config.frame;
        emit(
            out,
            t,
            Output::Belief(OccupancyGrid {
                header: self.header(t),
                info: MapMetaData {
                    map_load_time: Time::from_nanos(t),
                    resolution: frame.cell_size_m as f32,
                    width: nx as u32,
                    height: ny as u32,
                    origin: frame.corner_pose(),
                },
                data,
            }),
        );
    }
}
