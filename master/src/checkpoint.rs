//! Checkpoints (docs/protocol.md#run-directory-and-checkpoints): everything needed to continue a
//! run bit-identically, written atomically (temporary file, fsync, rename, fsync of the folder),
//! with a format version and a SHA-256 checksum; the last few are kept, and resume takes the newest
//! one that decodes.
//!
//! File layout: `KINEVOCK` · format version (u32 LE) · payload length (u64 LE) · payload
//! (postcard) · SHA-256 of everything before it.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use kinevo_sim::FitnessComponents;
use kinevo_sim::reteaching::Reteaching;

use crate::evolution::{Candidate, EvolutionState, Lifetime, RngState, TrialOutcome};
use crate::genotype::Genotype;
use crate::mutation::Origin;

const MAGIC: &[u8; 8] = b"KINEVOCK";
/// The checkpoint format this build writes. Formats 1 (no finished jobs), 2 (no teaching
/// phases) and 3 (no candidate lifetimes) are still read.
pub const FORMAT_VERSION: u32 = 4;
const HEADER: usize = 8 + 4 + 8;
const DIGEST: usize = 32;

/// The state of a run at the start of a generation, with the jobs of that generation already
/// reported (a checkpoint written on shutdown keeps them; results are deterministic, so
/// resuming with them gives what re-running them would).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The experiment this state belongs to; resume refuses another.
    pub experiment_hash: String,
    /// Lines of `history.jsonl` this state follows from (= generations finished).
    pub history_len: u32,
    pub evolution: EvolutionState,
    pub finished_jobs: Vec<FinishedJob>,
    /// The teaching phases so far (`[evolution] alternate`), oldest first: the last one's
    /// kinesthetic weights are those in force.
    pub teaching_phases: Vec<Reteaching>,
}

/// One reported job of the checkpoint's generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinishedJob {
    pub candidate: u32,
    pub trials: Vec<FinishedTrial>,
}

/// One trial of a finished job. Not the history's `TrialRecord`: that one skips an absent
/// failure when serialised, which postcard (not self-describing) cannot read back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinishedTrial {
    /// In the order of `kinevo_sim::Component::ALL`.
    pub components: Vec<f64>,
    pub failure: Option<String>,
}

impl FinishedJob {
    pub fn of(candidate: u32, outcomes: &[TrialOutcome]) -> Self {
        FinishedJob {
            candidate,
            trials: outcomes
                .iter()
                .map(|o| FinishedTrial {
                    components: o.components.as_slice().to_vec(),
                    failure: o.failure.clone(),
                })
                .collect(),
        }
    }

    /// The job's outcomes; `None` when a trial has more components than this build measures (a
    /// checkpoint of an older build lacks the ones added since, which read 0).
    pub fn outcomes(&self) -> Option<Vec<TrialOutcome>> {
        self.trials
            .iter()
            .map(|t| {
                Some(TrialOutcome {
                    components: FitnessComponents::from_stored(&t.components)?,
                    failure: t.failure.clone(),
                })
            })
            .collect()
    }
}

/// Format 3: candidates without their lifetime (`[evolution] parent_fitness`).
#[derive(Deserialize)]
struct CheckpointV3 {
    experiment_hash: String,
    history_len: u32,
    evolution: EvolutionStateV3,
    finished_jobs: Vec<FinishedJob>,
    teaching_phases: Vec<Reteaching>,
}

/// Format 2: no teaching phases.
#[derive(Deserialize)]
struct CheckpointV2 {
    experiment_hash: String,
    history_len: u32,
    evolution: EvolutionStateV3,
    finished_jobs: Vec<FinishedJob>,
}

/// Format 1: a checkpoint between two generations only.
#[derive(Deserialize)]
struct CheckpointV1 {
    experiment_hash: String,
    history_len: u32,
    evolution: EvolutionStateV3,
}

/// The evolution's state in formats 1–3: no candidate had a lifetime. (`Serialize` for the
/// tests, which write such files.)
#[derive(Serialize, Deserialize)]
struct EvolutionStateV3 {
    generation: u32,
    trial_level: usize,
    next_id: u64,
    candidates: Vec<CandidateV3>,
    rng: RngState,
}

#[derive(Serialize, Deserialize)]
struct CandidateV3 {
    id: u64,
    parent: Option<u64>,
    origin: Origin,
    genotype: Genotype,
}

impl From<EvolutionStateV3> for EvolutionState {
    fn from(v3: EvolutionStateV3) -> Self {
        EvolutionState {
            generation: v3.generation,
            trial_level: v3.trial_level,
            next_id: v3.next_id,
            candidates: v3
                .candidates
                .into_iter()
                .map(|c| Candidate {
                    id: c.id,
                    parent: c.parent,
                    origin: c.origin,
                    genotype: c.genotype,
                    lifetime: Lifetime::default(),
                })
                .collect(),
            rng: v3.rng,
        }
    }
}

/// What can go wrong reading or writing checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a kinevo checkpoint (bad magic)")]
    BadMagic { path: PathBuf },
    #[error("{path}: checkpoint format {found}, this kinevo reads format {FORMAT_VERSION}")]
    Version { path: PathBuf, found: u32 },
    #[error("{path}: truncated ({len} bytes, header says {expected})")]
    Truncated {
        path: PathBuf,
        len: usize,
        expected: usize,
    },
    #[error("{path}: checksum mismatch (the file is corrupt)")]
    Checksum { path: PathBuf },
    #[error("{path}: cannot decode: {message}")]
    Decode { path: PathBuf, message: String },
    #[error(
        "{path} follows from {needs} generations, but the history holds only {holds} complete ones (cut short?)"
    )]
    AheadOfHistory {
        path: PathBuf,
        needs: u32,
        holds: usize,
    },
}

impl Checkpoint {
    /// The file's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let payload = postcard::to_stdvec(self).expect("checkpoints always serialise");
        let mut bytes = Vec::with_capacity(HEADER + payload.len() + DIGEST);
        bytes.extend_from_slice(MAGIC);
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&payload);
        let digest = Sha256::digest(&bytes);
        bytes.extend_from_slice(&digest);
        bytes
    }

    /// Decodes and verifies a checkpoint; `path` is only for messages.
    pub fn decode(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let path = path.to_owned();
        if bytes.len() < HEADER + DIGEST {
            return Err(if bytes.len() >= 8 && &bytes[..8] != MAGIC {
                CheckpointError::BadMagic { path }
            } else {
                CheckpointError::Truncated {
                    path,
                    len: bytes.len(),
                    expected: HEADER + DIGEST,
                }
            });
        }
        if &bytes[..8] != MAGIC {
            return Err(CheckpointError::BadMagic { path });
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if !(1..=FORMAT_VERSION).contains(&version) {
            return Err(CheckpointError::Version {
                path,
                found: version,
            });
        }
        let payload_len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
        let expected = usize::try_from(payload_len)
            .ok()
            .and_then(|p| p.checked_add(HEADER + DIGEST))
            .unwrap_or(usize::MAX);
        if bytes.len() != expected {
            return Err(CheckpointError::Truncated {
                path,
                len: bytes.len(),
                expected,
            });
        }
        let (body, digest) = bytes.split_at(bytes.len() - DIGEST);
        if Sha256::digest(body).as_slice() != digest {
            return Err(CheckpointError::Checksum { path });
        }
        let decode_error = |e: postcard::Error| CheckpointError::Decode {
            path: path.clone(),
            message: e.to_string(),
        };
        if version == 1 {
            let v1: CheckpointV1 = postcard::from_bytes(&body[HEADER..]).map_err(decode_error)?;
            return Ok(Checkpoint {
                experiment_hash: v1.experiment_hash,
                history_len: v1.history_len,
                evolution: v1.evolution.into(),
                finished_jobs: Vec::new(),
                teaching_phases: Vec::new(),
            });
        }
        if version == 2 {
            let v2: CheckpointV2 = postcard::from_bytes(&body[HEADER..]).map_err(decode_error)?;
            return Ok(Checkpoint {
                experiment_hash: v2.experiment_hash,
                history_len: v2.history_len,
                evolution: v2.evolution.into(),
                finished_jobs: v2.finished_jobs,
                teaching_phases: Vec::new(),
            });
        }
        if version == 3 {
            let v3: CheckpointV3 = postcard::from_bytes(&body[HEADER..]).map_err(decode_error)?;
            return Ok(Checkpoint {
                experiment_hash: v3.experiment_hash,
                history_len: v3.history_len,
                evolution: v3.evolution.into(),
                finished_jobs: v3.finished_jobs,
                teaching_phases: v3.teaching_phases,
            });
        }
        postcard::from_bytes(&body[HEADER..]).map_err(decode_error)
    }
}

/// The `checkpoints/` folder of a run directory.
#[derive(Debug, Clone)]
pub struct CheckpointStore {
    dir: PathBuf,
    keep: usize,
}

/// The newest checkpoint that decoded, and the newer files that did not.
#[derive(Debug)]
pub struct Restored {
    pub checkpoint: Checkpoint,
    pub path: PathBuf,
    pub skipped: Vec<CheckpointError>,
}

impl CheckpointStore {
    /// Keeps the newest `keep` checkpoints (at least 1).
    pub fn new(dir: PathBuf, keep: usize) -> Self {
        CheckpointStore {
            dir,
            keep: keep.max(1),
        }
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
        move |source| CheckpointError::Io {
            path: path.to_owned(),
            source,
        }
    }

    /// Writes the checkpoint of the state after `history_len` generations, then prunes old ones.
    pub fn write(&self, checkpoint: &Checkpoint) -> Result<PathBuf, CheckpointError> {
        self.write_encoded(checkpoint.history_len, &checkpoint.encode())
    }

    /// [`Self::write`] for a checkpoint already encoded ([`Checkpoint::encode`]).
    pub fn write_encoded(
        &self,
        history_len: u32,
        bytes: &[u8],
    ) -> Result<PathBuf, CheckpointError> {
        self.stage(history_len, bytes)?.publish()
    }

    /// Writes and syncs the checkpoint under a temporary name, not yet visible to a resume:
    /// the slow half of a write, which can run while the history line is being stored.
    pub fn stage(&self, history_len: u32, bytes: &[u8]) -> Result<Staged<'_>, CheckpointError> {
        fs::create_dir_all(&self.dir).map_err(Self::io(&self.dir))?;
        let path = self.dir.join(format!("checkpoint-{history_len:06}.kvck"));
        let tmp = self
            .dir
            .join(format!(".checkpoint-{history_len:06}.kvck.tmp"));
        if let Err(e) = write_synced(&tmp, bytes) {
            let _ = fs::remove_file(&tmp);
            return Err(Self::io(&path)(e));
        }
        Ok(Staged {
            store: self,
            tmp,
            path,
        })
    }
}

/// A checkpoint written and synced under its temporary name ([`CheckpointStore::stage`]).
/// Dropped unpublished, it is removed.
#[derive(Debug)]
pub struct Staged<'a> {
    store: &'a CheckpointStore,
    tmp: PathBuf,
    path: PathBuf,
}

impl Staged<'_> {
    /// Renames the checkpoint into place (and syncs the directory), then prunes old ones.
    pub fn publish(mut self) -> Result<PathBuf, CheckpointError> {
        // On an error the temporary file is removed when `self` drops.
        publish(&self.tmp, &self.path).map_err(CheckpointStore::io(&self.path))?;
        self.tmp = PathBuf::new();
        for old in self.store.list()?.into_iter().rev().skip(self.store.keep) {
            // Pruning is housekeeping: a file that cannot be removed costs only disk.
            if let Err(e) = fs::remove_file(&old) {
                tracing::warn!(path = %old.display(), error = %e, "cannot remove old checkpoint");
            }
        }
        Ok(self.path.clone())
    }
}

impl Drop for Staged<'_> {
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

impl CheckpointStore {
    /// Checkpoint files, oldest first.
    pub fn list(&self) -> Result<Vec<PathBuf>, CheckpointError> {
        let entries = match fs::read_dir(&self.dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(Self::io(&self.dir)(e)),
        };
        let mut files: Vec<(u32, PathBuf)> = entries
            .filter_map(Result::ok)
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let n = name
                    .strip_prefix("checkpoint-")?
                    .strip_suffix(".kvck")?
                    .parse()
                    .ok()?;
                Some((n, e.path()))
            })
            .collect();
        files.sort();
        Ok(files.into_iter().map(|(_, p)| p).collect())
    }

    /// The newest checkpoint that decodes; `Ok(None)` when there is none at all.
    pub fn newest_valid(&self) -> Result<Option<Restored>, CheckpointError> {
        self.newest_valid_within(None)
    }

    /// [`Self::newest_valid`] among the checkpoints that follow from at most `history`
    /// generations, when given (the complete lines of a history cut short: an older checkpoint
    /// then resumes the run, and the generations after it are run again to the same results).
    pub fn newest_valid_within(
        &self,
        history: Option<usize>,
    ) -> Result<Option<Restored>, CheckpointError> {
        let mut skipped = Vec::new();
        for path in self.list()?.into_iter().rev() {
            let decoded = fs::read(&path)
                .map_err(Self::io(&path))
                .and_then(|bytes| Checkpoint::decode(&bytes, &path))
                .and_then(|checkpoint| match history {
                    Some(holds) if checkpoint.history_len as usize > holds => {
                        Err(CheckpointError::AheadOfHistory {
                            path: path.clone(),
                            needs: checkpoint.history_len,
                            holds,
                        })
                    }
                    _ => Ok(checkpoint),
                });
            match decoded {
                Ok(checkpoint) => {
                    return Ok(Some(Restored {
                        checkpoint,
                        path,
                        skipped,
                    }));
                }
                Err(e) => skipped.push(e),
            }
        }
        if let Some(last) = skipped.pop() {
            // Every file is bad: that is an error to show, not an empty run to start over.
            return Err(last);
        }
        Ok(None)
    }
}

/// Writes `bytes` to `tmp`, syncs it, renames it over `path` and syncs the folder, so `path` holds
/// either the old content or the whole new one, even across a crash.
pub fn write_atomically(tmp: &Path, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let result = write_synced(tmp, bytes).and_then(|()| publish(tmp, path));
    if result.is_err() {
        let _ = fs::remove_file(tmp);
    }
    result
}

/// Creates `tmp` with `bytes` and syncs it.
fn write_synced(tmp: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = File::create(tmp)?;
    file.write_all(bytes)?;
    file.sync_all()
}

/// Renames a synced `tmp` to `path` and syncs the directory, so the new name survives a crash.
fn publish(tmp: &Path, path: &Path) -> std::io::Result<()> {
    fs::rename(tmp, path)?;
    if let Some(dir) = path.parent() {
        File::open(dir)?.sync_all()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evolution::{Evolution, RngState};
    use kinevo_sim::Experiment;

    fn checkpoint(n: u32) -> Checkpoint {
        let e = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\nparents = 3\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap();
        Checkpoint {
            experiment_hash: "abc".into(),
            history_len: n,
            evolution: Evolution::new(&e).state(),
            finished_jobs: vec![FinishedJob {
                candidate: 1,
                trials: vec![FinishedTrial {
                    components: vec![0.5; 8],
                    failure: Some("exploded".into()),
                }],
            }],
            teaching_phases: Vec::new(),
        }
    }

    #[test]
    fn round_trips() {
        let mut c = checkpoint(3);
        assert_eq!(Checkpoint::decode(&c.encode(), Path::new("x")).unwrap(), c);
        let _: &RngState = &c.evolution.rng;
        // A parent's lifetime (`parent_fitness = "lifetime"` or `"lower_bound"`) comes back to
        // the last bit.
        c.evolution.candidates[0].lifetime = Lifetime {
            trials: 48,
            score_sum: 31.123_456_789_012_345,
        };
        assert_eq!(Checkpoint::decode(&c.encode(), Path::new("x")).unwrap(), c);
    }

    #[test]
    fn format_1_files_are_still_read() {
        #[derive(Serialize)]
        struct V1<'a> {
            experiment_hash: &'a str,
            history_len: u32,
            evolution: EvolutionStateV3,
        }
        let c = checkpoint(4);
        let payload = postcard::to_stdvec(&V1 {
            experiment_hash: &c.experiment_hash,
            history_len: c.history_len,
            evolution: without_lifetimes(&c.evolution),
        })
        .unwrap();
        let bytes = file_of_format(1, &payload);
        let read = Checkpoint::decode(&bytes, Path::new("old.kvck")).unwrap();
        assert_eq!(read.evolution, c.evolution);
        assert!(read.finished_jobs.is_empty());
    }

    #[test]
    fn format_2_files_are_still_read_with_their_jobs_of_8_components() {
        #[derive(Serialize)]
        struct V2<'a> {
            experiment_hash: &'a str,
            history_len: u32,
            evolution: EvolutionStateV3,
            finished_jobs: &'a [FinishedJob],
        }
        let c = checkpoint(4);
        let payload = postcard::to_stdvec(&V2 {
            experiment_hash: &c.experiment_hash,
            history_len: c.history_len,
            evolution: without_lifetimes(&c.evolution),
            finished_jobs: &c.finished_jobs,
        })
        .unwrap();
        let bytes = file_of_format(2, &payload);
        let read = Checkpoint::decode(&bytes, Path::new("old.kvck")).unwrap();
        assert_eq!(read, c);
        // Written before demo_dist existed: that component reads 0.
        let outcomes = read.finished_jobs[0].outcomes().unwrap();
        assert_eq!(
            outcomes[0].components.get(kinevo_sim::Component::Force),
            0.5
        );
        assert_eq!(
            outcomes[0].components.get(kinevo_sim::Component::DemoDist),
            0.0
        );
    }

    /// A checkpoint file of format `version` around `payload`, as that format's build wrote it.
    fn file_of_format(version: u32, payload: &[u8]) -> Vec<u8> {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&version.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(payload);
        let digest = Sha256::digest(&bytes);
        bytes.extend_from_slice(&digest);
        bytes
    }

    /// `state` as formats 1–3 stored it: its candidates' lifetimes (all empty) left out.
    fn without_lifetimes(state: &EvolutionState) -> EvolutionStateV3 {
        assert!(
            state
                .candidates
                .iter()
                .all(|c| c.lifetime == Lifetime::default())
        );
        EvolutionStateV3 {
            generation: state.generation,
            trial_level: state.trial_level,
            next_id: state.next_id,
            candidates: state
                .candidates
                .iter()
                .map(|c| CandidateV3 {
                    id: c.id,
                    parent: c.parent,
                    origin: c.origin,
                    genotype: c.genotype.clone(),
                })
                .collect(),
            rng: state.rng.clone(),
        }
    }

    #[test]
    fn format_3_files_are_still_read_with_their_teaching_phases() {
        #[derive(Serialize)]
        struct V3<'a> {
            experiment_hash: &'a str,
            history_len: u32,
            evolution: EvolutionStateV3,
            finished_jobs: &'a [FinishedJob],
            teaching_phases: &'a [Reteaching],
        }
        let mut c = checkpoint(4);
        c.teaching_phases.push(Reteaching {
            generation: 5,
            genes: vec![1, 2, 3],
            watched: vec![0.25; 9],
            watched_trials: 8,
            watched_held: 2,
            subtask: kinevo_sim::reteaching::SubTask::Lift,
            demonstrations: 4,
            tried: 5,
            pairs: 1200,
            mse_before: 1e-3,
            mse_after: 5e-4,
            kinesthetic_weights: vec![0.5, -0.25],
        });
        let payload = postcard::to_stdvec(&V3 {
            experiment_hash: &c.experiment_hash,
            history_len: c.history_len,
            evolution: without_lifetimes(&c.evolution),
            finished_jobs: &c.finished_jobs,
            teaching_phases: &c.teaching_phases,
        })
        .unwrap();
        let bytes = file_of_format(3, &payload);
        assert_eq!(
            Checkpoint::decode(&bytes, Path::new("old.kvck")).unwrap(),
            c
        );
    }

    #[test]
    fn truncated_and_bit_flipped_files_are_refused() {
        let bytes = checkpoint(1).encode();
        let p = Path::new("x");
        for cut in [0, 7, 20, bytes.len() - 1] {
            assert!(
                Checkpoint::decode(&bytes[..cut], p).is_err(),
                "cut at {cut}"
            );
        }
        for at in [0, 9, 15, 30, bytes.len() / 2, bytes.len() - 1] {
            let mut bad = bytes.clone();
            bad[at] ^= 0x10;
            assert!(Checkpoint::decode(&bad, p).is_err(), "flip at {at}");
        }
    }

    #[test]
    fn keeps_the_last_n_and_falls_back_past_a_corrupt_newest() {
        let dir = tempfile::tempdir().unwrap();
        let store = CheckpointStore::new(dir.path().join("checkpoints"), 2);
        for n in 0..4 {
            store.write(&checkpoint(n)).unwrap();
        }
        let files = store.list().unwrap();
        assert_eq!(files.len(), 2);
        let newest = files.last().unwrap();
        let bytes = fs::read(newest).unwrap();
        fs::write(newest, &bytes[..bytes.len() / 2]).unwrap();
        let restored = store.newest_valid().unwrap().unwrap();
        assert_eq!(restored.checkpoint.history_len, 2);
        assert_eq!(restored.skipped.len(), 1);
        assert!(restored.skipped[0].to_string().contains("truncated"));
    }
}
