//! While the master is away (not started yet, restarting after a crash): how long to wait before
//! the next try, when to say so, when to give up.

use std::time::{Duration, Instant};

/// How long the master has been away, and when the worker last said so.
#[derive(Debug, Default)]
pub(crate) struct Absence {
    since: Option<Instant>,
    last_complaint: Option<Instant>,
}

/// What to do after another failed try.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Retry {
    /// Away longer than the worker waits: give up.
    GiveUp { waited: Duration },
    /// Try again after `pause`; `complain`: say that the master is away (at most once a
    /// minute).
    After { pause: Duration, complain: bool },
}

impl Absence {
    /// Whether the master is away, as far as the worker knows.
    pub(crate) fn is_away(&self) -> bool {
        self.since.is_some()
    }

    /// The master answered: a later absence counts from its own start.
    pub(crate) fn ended(&mut self) {
        self.since = None;
    }

    /// Another try failed at `now`; the worker gives up past `give_up_after` (`None`: never).
    pub(crate) fn retry(&mut self, now: Instant, give_up_after: Option<Duration>) -> Retry {
        let since = *self.since.get_or_insert(now);
        let waited = now - since;
        if let Some(limit) = give_up_after
            && waited > limit
        {
            return Retry::GiveUp { waited };
        }
        let complain = self
            .last_complaint
            .is_none_or(|t| now - t > Duration::from_secs(60));
        if complain {
            self.last_complaint = Some(now);
        }
        Retry::After {
            pause: backoff(waited),
            complain,
        }
    }
}

/// The pause before the next try after `waited` away: 200 ms, doubled for each second waited,
/// at most 5 s.
fn backoff(waited: Duration) -> Duration {
    let backoff =
        Duration::from_millis(200) * 2u32.saturating_pow((waited.as_secs() as u32).min(5));
    backoff.min(Duration::from_secs(5))
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    fn pause(retry: Retry) -> Duration {
        match retry {
            Retry::After { pause, .. } => pause,
            Retry::GiveUp { .. } => panic!("gave up"),
        }
    }

    #[test]
    fn the_backoff_doubles_each_second_up_to_five_seconds() {
        let t0 = Instant::now();
        let mut absence = Absence::default();
        assert!(!absence.is_away());
        let pauses: Vec<u64> = [0, 1, 2, 3, 4, 5, 60, 3600]
            .into_iter()
            .map(|s| pause(absence.retry(t0 + s * S, None)).as_millis() as u64)
            .collect();
        assert_eq!(pauses, [200, 400, 800, 1600, 3200, 5000, 5000, 5000]);
        assert!(absence.is_away());
    }

    #[test]
    fn the_worker_complains_at_most_once_a_minute() {
        let t0 = Instant::now();
        let mut absence = Absence::default();
        let complaints: Vec<(u32, bool)> = [0, 1, 59, 60, 61, 62, 122]
            .into_iter()
            .map(|s| match absence.retry(t0 + s * S, None) {
                Retry::After { complain, .. } => (s, complain),
                Retry::GiveUp { .. } => panic!("gave up"),
            })
            .collect();
        assert_eq!(
            complaints,
            [
                (0, true),
                (1, false),
                (59, false),
                (60, false),
                (61, true),
                (62, false),
                (122, true)
            ]
        );
    }

    #[test]
    fn the_worker_gives_up_only_past_its_limit() {
        let t0 = Instant::now();
        let mut absence = Absence::default();
        let limit = Some(10 * S);
        assert!(matches!(absence.retry(t0, limit), Retry::After { .. }));
        assert!(matches!(
            absence.retry(t0 + 10 * S, limit),
            Retry::After { .. }
        ));
        let late = t0 + 10 * S + Duration::from_millis(1);
        assert_eq!(
            absence.retry(late, limit),
            Retry::GiveUp {
                waited: 10 * S + Duration::from_millis(1)
            }
        );
        let mut patient = Absence::default();
        assert!(matches!(patient.retry(t0, None), Retry::After { .. }));
        assert!(matches!(
            patient.retry(t0 + 100_000 * S, None),
            Retry::After { .. }
        ));
    }

    #[test]
    fn an_answer_ends_the_absence_but_not_the_quiet_minute() {
        let t0 = Instant::now();
        let mut absence = Absence::default();
        absence.retry(t0, Some(10 * S));
        absence.retry(t0 + 4 * S, Some(10 * S));
        absence.ended();
        assert!(!absence.is_away());
        // A new absence: counted from its start, not given up on, and not complained about
        // again within the minute.
        assert_eq!(
            absence.retry(t0 + 20 * S, Some(10 * S)),
            Retry::After {
                pause: Duration::from_millis(200),
                complain: false
            }
        );
    }
}
