//! The teacher's phases — the one list of them — and how recurrent phase units encode one
//! (`[network] phase_units`).

/// A phase of the teacher's demonstration, in the order a demonstration goes through them (reach
/// uses the first, grasp the first three, move all seven).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Approach,
    Close,
    Lift,
    Carry,
    Lower,
    Hold,
    Release,
}

impl Phase {
    pub const ALL: [Phase; 7] = [
        Phase::Approach,
        Phase::Close,
        Phase::Lift,
        Phase::Carry,
        Phase::Lower,
        Phase::Hold,
        Phase::Release,
    ];

    /// The phase's place in [`Phase::ALL`]: the value [`phase_code`] encodes and teaching files
    /// record.
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            Phase::Approach => "approach",
            Phase::Close => "close",
            Phase::Lift => "lift",
            Phase::Carry => "carry",
            Phase::Lower => "lower",
            Phase::Hold => "hold",
            Phase::Release => "release",
        }
    }
}

/// The most phase units an experiment may ask for: one-hot over every phase.
pub const MAX_PHASE_UNITS: usize = Phase::ALL.len();

/// A phase unit's value for "off" and "on": targets a sigmoid output reaches with finite weights.
pub const PHASE_OFF: f64 = 0.1;
pub const PHASE_ON: f64 = 0.9;

/// The code of phase `index` (of [`Phase::ALL`]) over `units` phase units, as teaching gives it
/// and a trial starts from (phase 0, approach): one-hot when there is a unit per phase, otherwise
/// the phase's Gray code (bit k on unit k), so that consecutive phases differ in one unit.
pub fn phase_code(units: usize, index: usize, out: &mut [f64]) {
    debug_assert_eq!(out.len(), units);
    let bits = if units >= MAX_PHASE_UNITS {
        1usize << index
    } else {
        index ^ (index >> 1)
    };
    for (k, v) in out.iter_mut().enumerate() {
        *v = if bits >> k & 1 == 1 {
            PHASE_ON
        } else {
            PHASE_OFF
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_phase_sits_at_its_index_and_has_its_own_name() {
        for (i, p) in Phase::ALL.iter().enumerate() {
            assert_eq!(p.index(), i);
        }
        let names: std::collections::BTreeSet<&str> = Phase::ALL.iter().map(|p| p.name()).collect();
        assert_eq!(names.len(), MAX_PHASE_UNITS);
    }
}
