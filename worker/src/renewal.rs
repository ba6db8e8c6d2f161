//! Keeping the leases of the jobs in hand while their trials run.

use std::future::Future;
use std::time::Duration;

use kinevo_proto::v1 as pb;

use crate::config::{Client, WorkerConfig};

/// How often the leases of `jobs` are renewed: three times within the shortest, and no more
/// often than every 100 ms.
pub(crate) fn interval(jobs: &[pb::Job]) -> Duration {
    let shortest = jobs.iter().map(|j| j.lease_ms).min().unwrap_or(0);
    Duration::from_millis((shortest / 3).max(100))
}

/// Awaits `work`, renewing the leases of `jobs` every [`interval`] until it is done. A renewal
/// that fails changes nothing: the report says whether the lease still held.
pub(crate) async fn renewing<T>(
    client: &mut Client,
    config: &WorkerConfig,
    jobs: &[pb::Job],
    work: impl Future<Output = T>,
) -> T {
    tokio::pin!(work);
    let every = interval(jobs);
    loop {
        tokio::select! {
            done = &mut work => return done,
            () = tokio::time::sleep(every) => {
                for job in jobs {
                    let renewal = pb::RenewRequest {
                        worker: config.identity(),
                        job_id: job.job_id,
                        experiment_hash: job.experiment_hash.clone(),
                    };
                    let _ = client.renew(renewal).await;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leased_for(lease_ms: u64) -> pb::Job {
        pb::Job {
            lease_ms,
            ..pb::Job::default()
        }
    }

    #[test]
    fn leases_are_renewed_three_times_within_the_shortest() {
        let ms = |jobs: &[pb::Job]| interval(jobs).as_millis();
        assert_eq!(ms(&[leased_for(60_000)]), 20_000);
        assert_eq!(ms(&[leased_for(60_000), leased_for(30_000)]), 10_000);
        assert_eq!(
            ms(&[leased_for(150)]),
            100,
            "no more often than every 100 ms"
        );
        assert_eq!(ms(&[]), 100);
    }

    #[tokio::test]
    async fn the_work_s_result_comes_back_though_no_renewal_reaches_the_master() {
        let config = crate::session::tests::config("http://127.0.0.1:1");
        let mut client = crate::session::tests::lazy_client(&config);
        let jobs = [leased_for(300), leased_for(300)];
        let work = async {
            tokio::time::sleep(Duration::from_millis(350)).await;
            42
        };
        assert_eq!(renewing(&mut client, &config, &jobs, work).await, 42);
    }
}
