//! The study's journal: every finished trial appended to `trials.jsonl` as it ends, so
//! that a shard that is killed (a pre-empted batch job, a lost machine) loses only the
//! trials in flight, and `--resume` runs only the rest.
//!
//! ```text
//!  line 1      {"study": StudyParams, "shard": Shard}     the header, written at creation
//!  line 2..    TrialResult                                 one per finished trial, in the
//!                                                          order they finish, each flushed
//!                                                          and synced before the next
//! ```
//!
//! A resumed journal must be the same study and the same shard (the header), hold only
//! trials of that shard, each once, with one outcome per controller in the study's order.
//! Only its last line may be cut short (the process died while writing it): that trial is
//! run again, and the cut line is dropped before anything is appended.

use super::{Shard, StudyParams, TrialResult};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The journal's file name in a study's output folder.
pub const JOURNAL_FILE: &str = "trials.jsonl";

/// The journal's first line.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct Header {
    study: StudyParams,
    shard: Shard,
}

/// Why a journal cannot be written or resumed.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The journal.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
    /// The journal is of another study or shard.
    #[error("{path} is the journal of '{found}', not of '{expected}': resume it with its own command, or give this study another --out")]
    OtherStudy {
        /// The journal.
        path: PathBuf,
        /// Its study and shard.
        found: String,
        /// This run's.
        expected: String,
    },
    /// A line before the last is not a trial (the file was edited or is not a journal).
    #[error("{path}, line {line}: {reason}")]
    Corrupt {
        /// The journal.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
}

/// An open journal, appended to from any thread.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: Mutex<File>,
}

impl Journal {
    /// Start a new journal at `path` (an existing one is replaced).
    pub fn create(path: &Path, study: &StudyParams, shard: Shard) -> Result<Journal, JournalError> {
        let io = io_error(path);
        let file = File::create(path).map_err(io)?;
        let journal = Journal {
            path: path.to_path_buf(),
            file: Mutex::new(file),
        };
        let header = Header {
            study: study.clone(),
            shard,
        };
        journal.append_line(&serde_json::to_string(&header).map_err(|e| io(e.into()))?)?;
        Ok(journal)
    }

    /// Open the journal at `path` to go on with it, with the trials it already holds; a
    /// journal that does not exist yet is created.
    pub fn resume(path: &Path, study: &StudyParams, shard: Shard) -> Result<(Journal, Vec<TrialResult>), JournalError> {
        let io = io_error(path);
        let file = match File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Ok((Journal::create(path, study, shard)?, Vec::new()));
            }
            Err(e) => return Err(io(e)),
        };
        let Some((trials, kept_bytes)) = read(path, BufReader::new(file), study, shard)? else {
            return Ok((Journal::create(path, study, shard)?, Vec::new()));
        };
        // Appending: every write goes to the end, after the cut last line is dropped.
        let file = OpenOptions::new().append(true).open(path).map_err(io)?;
        file.set_len(kept_bytes).map_err(io)?;
        let journal = Journal {
            path: path.to_path_buf(),
            file: Mutex::new(file),
        };
        Ok((journal, trials))
    }

    /// Append one finished trial, flushed and synced to disk before this returns.
    pub fn append(&self, trial: &TrialResult) -> Result<(), JournalError> {
        let line = serde_json::to_string(trial).map_err(|e| io_error(&self.path)(e.into()))?;
        self.append_line(&line)
    }

    fn append_line(&self, line: &str) -> Result<(), JournalError> {
        let io = io_error(&self.path);
        // A poisoned lock only means another writer panicked; the file itself is whole
        // up to its last complete line.
        let mut file = self.file.lock().unwrap_or_else(|p| p.into_inner());
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        file.write_all(&bytes).map_err(io)?;
        file.flush().map_err(io)?;
        file.sync_data().map_err(io)
    }
}

/// The trials of a journal and the length of its whole lines in bytes (what to keep);
/// `None` if not even its header is whole.
fn read(
    path: &Path,
    mut reader: impl BufRead,
    study: &StudyParams,
    shard: Shard,
) -> Result<Option<(Vec<TrialResult>, u64)>, JournalError> {
    let corrupt = |line: usize, reason: String| JournalError::Corrupt {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let mut lines = Vec::new();
    let mut buf = String::new();
    loop {
        buf.clear();
        let n = reader.read_line(&mut buf).map_err(io_error(path))?;
        if n == 0 {
            break;
        }
        lines.push(buf.clone());
    }
    // A line without its newline is one the process died writing.
    let whole = lines.iter().take_while(|l| l.ends_with('\n')).count();
    if whole + 1 < lines.len() {
        return Err(corrupt(
            whole + 1,
            "a line without its end in the middle of the file".into(),
        ));
    }
    let kept: u64 = lines[..whole].iter().map(|l| l.len() as u64).sum();
    let Some(first) = lines.first().filter(|_| whole > 0) else {
        // Not even the header is whole: the journal starts again.
        return Ok(None);
    };
    let header: Header = serde_json::from_str(first).map_err(|e| corrupt(1, format!("not a study journal: {e}")))?;
    if header.study != *study || header.shard != shard {
        return Err(JournalError::OtherStudy {
            path: path.to_path_buf(),
            found: describe(&header.study, header.shard),
            expected: describe(study, shard),
        });
    }
    let range = shard.range(study.trials);
    let mut seen = std::collections::BTreeSet::new();
    let mut trials = Vec::new();
    for (k, line) in lines[1..whole].iter().enumerate() {
        let number = k + 2;
        let trial: TrialResult = serde_json::from_str(line).map_err(|e| corrupt(number, e.to_string()))?;
        let index = trial.trial.index;
        if !range.contains(&index) {
            return Err(corrupt(
                number,
                format!("trial {index} is not in shard {}/{}", shard.index, shard.count),
            ));
        }
        if !seen.insert(index) {
            return Err(corrupt(number, format!("trial {index} a second time")));
        }
        let order: Vec<_> = trial.outcomes.iter().map(|o| o.controller).collect();
        if order != study.controllers {
            return Err(corrupt(
                number,
                format!(
                    "trial {index}: outcomes of {order:?}, the study runs {:?}",
                    study.controllers
                ),
            ));
        }
        trials.push(trial);
    }
    Ok(Some((trials, kept)))
}

/// Wraps an I/O failure on the journal at `path`.
fn io_error(path: &Path) -> impl Fn(std::io::Error) -> JournalError + Copy + '_ {
    move |source| JournalError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A study and shard in words, for errors.
fn describe(study: &StudyParams, shard: Shard) -> String {
    format!("{} --shard {}/{}", study.command(), shard.index, shard.count)
}
