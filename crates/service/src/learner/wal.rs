//! The write-ahead log: every change an acknowledgement promises, on disk before the ack.
//!
//! A checkpoint is a snapshot; between two of them the learner applies batches and
//! registrations that a kill -9 or an OOM would otherwise lose although their senders were
//! told they are safe. Each applied batch (and each registration, whose run id the batches
//! that follow depend on) is appended here before it is acknowledged; `--resume` loads the
//! checkpoint and replays the log from the checkpoint's segment on. At each checkpoint the
//! log moves to a new segment, and the segments the checkpoint covers are deleted once it is
//! in place (so the log holds at most one checkpoint interval of data).
//!
//! Layout: `RUN/wal/<segment>.log`, segment numbers increasing. A record is
//! `[u32 length][u32 crc32][u8 kind][body]` (little-endian; the CRC covers kind and body),
//! body a protobuf message. A record cut short by a crash fails its length or CRC check and
//! ends the replay of its segment: it was never acknowledged.
//!
//! The fsync policy (Redis' AOF has the same three): `always` before every acknowledgement
//! (survives power loss), `interval` at most a second behind, `off` to the OS. All three
//! survive a kill of the process: a record is written (`write(2)`) before its ack is sent.

use crate::ServiceError;
use prost::Message;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use uavirs_proto::v1::{RegisterRequest, TransitionBatch};

/// When the log is fsynced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FsyncPolicy {
    /// Before every acknowledgement.
    Always,
    /// At the first append at least [`FSYNC_INTERVAL`] after the last fsync.
    #[default]
    Interval,
    /// Never (the OS writes back when it likes; a process kill still loses nothing).
    Off,
}

impl std::str::FromStr for FsyncPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "always" => Ok(Self::Always),
            "interval" => Ok(Self::Interval),
            "off" => Ok(Self::Off),
            other => Err(format!(
                "unknown fsync policy {other:?} (expected always, interval or off)"
            )),
        }
    }
}

/// How far `interval` may lag.
pub const FSYNC_INTERVAL: Duration = Duration::from_secs(1);

/// Largest record body accepted on replay (a batch is bounded by the message limit).
const MAX_RECORD_BYTES: usize = 1 << 30;

/// One logged change.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// A registration (the run id it sets decides which batches are admitted).
    Register(RegisterRequest),
    /// A batch that was admitted and inserted.
    Batch(TransitionBatch),
    /// A batch that was admitted but refused (its sequence number is consumed); no payload.
    Refused(TransitionBatch),
}

const KIND_REGISTER: u8 = 1;
const KIND_BATCH: u8 = 2;
const KIND_REFUSED: u8 = 3;

impl Record {
    fn decode(kind: u8, body: &[u8]) -> Option<Record> {
        match kind {
            KIND_REGISTER => RegisterRequest::decode(body).ok().map(Record::Register),
            KIND_BATCH => TransitionBatch::decode(body).ok().map(Record::Batch),
            KIND_REFUSED => TransitionBatch::decode(body).ok().map(Record::Refused),
            _ => None,
        }
    }
}

/// The open log of a learner process.
pub struct Wal {
    dir: PathBuf,
    segment: u64,
    file: File,
    policy: FsyncPolicy,
    last_sync: Instant,
    unsynced: bool,
    /// Bytes in the segments not yet covered by a checkpoint.
    bytes: u64,
    buf: Vec<u8>,
}

fn segment_path(dir: &Path, segment: u64) -> PathBuf {
    dir.join(format!("{segment:020}.log"))
}

/// The segment numbers in `dir`, ascending.
fn segments(dir: &Path) -> Result<Vec<u64>, ServiceError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(ServiceError::io(dir, e)),
    };
    let mut found = Vec::new();
    for entry in entries {
        let name = entry.map_err(|e| ServiceError::io(dir, e))?.file_name();
        let name = name.to_string_lossy();
        if let Some(n) = name.strip_suffix(".log").and_then(|s| s.parse().ok()) {
            found.push(n);
        }
    }
    found.sort_unstable();
    Ok(found)
}

fn sync_dir(dir: &Path) -> Result<(), ServiceError> {
    File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| ServiceError::io(dir, e))
}

/// The log directory of run directory `out`.
pub fn dir_of(out: &Path) -> PathBuf {
    out.join("wal")
}

impl Wal {
    /// Opens a new segment after every existing one in `out`'s log.
    pub fn open(out: &Path, policy: FsyncPolicy) -> Result<Wal, ServiceError> {
        let dir = dir_of(out);
        std::fs::create_dir_all(&dir).map_err(|e| ServiceError::io(&dir, e))?;
        let existing = segments(&dir)?;
        let segment = existing.last().map_or(1, |last| last + 1);
        let file = Self::create_segment(&dir, segment)?;
        // The new segment is empty: the earlier ones are what a resume would replay.
        let bytes = existing
            .iter()
            .filter_map(|&s| std::fs::metadata(segment_path(&dir, s)).ok())
            .map(|m| m.len())
            .sum();
        Ok(Wal {
            dir,
            segment,
            file,
            policy,
            last_sync: Instant::now(),
            unsynced: false,
            bytes,
            buf: Vec::new(),
        })
    }

    fn create_segment(dir: &Path, segment: u64) -> Result<File, ServiceError> {
        let path = segment_path(dir, segment);
        let file = File::options()
            .create_new(true)
            .append(true)
            .open(&path)
            .map_err(|e| ServiceError::io(&path, e))?;
        // The new name must survive a power loss as well as the records in it.
        sync_dir(dir)?;
        Ok(file)
    }

    /// The segment new records go to.
    pub fn segment(&self) -> u64 {
        self.segment
    }

    /// Bytes of log a resume would replay now (at most one checkpoint interval's worth).
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Logs a registration.
    pub fn append_register(&mut self, r: &RegisterRequest) -> Result<(), ServiceError> {
        self.append(KIND_REGISTER, r)
    }

    /// Logs an admitted batch, payload and reports included.
    pub fn append_batch(&mut self, b: &TransitionBatch) -> Result<(), ServiceError> {
        self.append(KIND_BATCH, b)
    }

    /// Logs that an admitted batch was refused: only its identity (it consumed a sequence).
    pub fn append_refused(&mut self, b: &TransitionBatch) -> Result<(), ServiceError> {
        let header = TransitionBatch {
            worker_id: b.worker_id,
            run_id: b.run_id,
            sequence: b.sequence,
            ..TransitionBatch::default()
        };
        self.append(KIND_REFUSED, &header)
    }

    /// Appends one record, fsyncing as the policy says. Written (not only buffered) on return.
    fn append(&mut self, kind: u8, body: &impl Message) -> Result<(), ServiceError> {
        self.buf.clear();
        self.buf.extend_from_slice(&[0; 9]);
        // Encoding into a Vec cannot fail (it grows).
        let _ = body.encode(&mut self.buf);
        let body_len = self.buf.len() - 9;
        self.buf[8] = kind;
        let crc = crc32fast::hash(&self.buf[8..]);
        self.buf[0..4].copy_from_slice(&(body_len as u32).to_le_bytes());
        self.buf[4..8].copy_from_slice(&crc.to_le_bytes());
        if let Err(e) = self.file.write_all(&self.buf) {
            return Err(ServiceError::io(segment_path(&self.dir, self.segment), e));
        }
        self.bytes += self.buf.len() as u64;
        self.unsynced = true;
        let due = match self.policy {
            FsyncPolicy::Always => true,
            FsyncPolicy::Interval => self.last_sync.elapsed() >= FSYNC_INTERVAL,
            FsyncPolicy::Off => false,
        };
        if due {
            self.sync()?;
        }
        Ok(())
    }

    fn sync(&mut self) -> Result<(), ServiceError> {
        if self.unsynced {
            self.file
                .sync_data()
                .map_err(|e| ServiceError::io(segment_path(&self.dir, self.segment), e))?;
            self.unsynced = false;
        }
        self.last_sync = Instant::now();
        Ok(())
    }

    /// Starts a new segment and returns its number: a checkpoint taken now covers every
    /// record before it (the caller must hold off appends until the checkpoint has its state).
    pub fn rotate(&mut self) -> Result<u64, ServiceError> {
        self.sync()?;
        let next = self.segment + 1;
        self.file = Self::create_segment(&self.dir, next)?;
        self.segment = next;
        Ok(next)
    }

    /// Deletes the segments before `segment` (a checkpoint that covers them is in place).
    pub fn prune(&mut self, segment: u64) -> Result<(), ServiceError> {
        for s in segments(&self.dir)?.into_iter().filter(|&s| s < segment) {
            let path = segment_path(&self.dir, s);
            let len = std::fs::metadata(&path).map_or(0, |m| m.len());
            std::fs::remove_file(&path).map_err(|e| ServiceError::io(&path, e))?;
            self.bytes = self.bytes.saturating_sub(len);
        }
        Ok(())
    }
}

/// What a replay found.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Replayed {
    pub records: u64,
    /// Segments that ended in a torn or corrupt record (normal for the last one after a kill).
    pub torn: u64,
}

/// Calls `apply` on every record of `out`'s log from segment `from` on, in order.
pub fn replay(
    out: &Path,
    from: u64,
    mut apply: impl FnMut(Record) -> Result<(), ServiceError>,
) -> Result<Replayed, ServiceError> {
    let dir = dir_of(out);
    let mut seen = Replayed::default();
    for segment in segments(&dir)?.into_iter().filter(|&s| s >= from) {
        let path = segment_path(&dir, segment);
        let mut bytes = Vec::new();
        File::open(&path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|e| ServiceError::io(&path, e))?;
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            let Some((record, used)) = next_record(rest) else {
                tracing::warn!(segment = %path.display(), offset = bytes.len() - rest.len(), "write-ahead log ends in a torn record (never acknowledged); ignoring the rest of the segment");
                seen.torn += 1;
                break;
            };
            apply(record)?;
            seen.records += 1;
            rest = &rest[used..];
        }
    }
    Ok(seen)
}

/// Decodes the record at the start of `bytes`, with the bytes it used.
fn next_record(bytes: &[u8]) -> Option<(Record, usize)> {
    let header = bytes.get(..9)?;
    let len = u32::from_le_bytes(header[0..4].try_into().ok()?) as usize;
    let crc = u32::from_le_bytes(header[4..8].try_into().ok()?);
    if len > MAX_RECORD_BYTES {
        return None;
    }
    let checked = bytes.get(8..9 + len)?;
    if crc32fast::hash(checked) != crc {
        return None;
    }
    Some((Record::decode(checked[0], &checked[1..])?, 9 + len))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("uavirs-wal-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn batch(sequence: u64) -> TransitionBatch {
        TransitionBatch {
            worker_id: 3,
            run_id: 9,
            sequence,
            rows: 2,
            payload: vec![1, 2, 3, 4].into(),
            ..TransitionBatch::default()
        }
    }

    fn read_all(out: &Path, from: u64) -> (Vec<Record>, Replayed) {
        let mut got = Vec::new();
        let seen = replay(out, from, |r| {
            got.push(r);
            Ok(())
        })
        .unwrap();
        (got, seen)
    }

    #[test]
    fn records_come_back_in_order_from_the_checkpoint_segment_on() {
        let out = scratch("order");
        let mut wal = Wal::open(&out, FsyncPolicy::Always).unwrap();
        let request = RegisterRequest {
            name: "w".into(),
            envs: 2,
            run_id: 9,
            ..RegisterRequest::default()
        };
        wal.append_register(&request).unwrap();
        wal.append_batch(&batch(0)).unwrap();
        let covered_from = wal.rotate().unwrap();
        wal.append_refused(&batch(1)).unwrap();
        wal.append_batch(&batch(2)).unwrap();
        let (all, _) = read_all(&out, 0);
        assert_eq!(all.len(), 4);
        assert_eq!(all[0], Record::Register(request));
        let (after, seen) = read_all(&out, covered_from);
        let refused = TransitionBatch {
            rows: 0,
            payload: Default::default(),
            ..batch(1)
        };
        assert_eq!(
            after,
            vec![Record::Refused(refused), Record::Batch(batch(2))]
        );
        assert_eq!(seen.torn, 0);
        wal.prune(covered_from).unwrap();
        assert_eq!(read_all(&out, 0).0.len(), 2, "covered segments deleted");
        // A new process appends to a new segment after the old ones.
        let again = Wal::open(&out, FsyncPolicy::Off).unwrap();
        assert!(again.segment() > covered_from);
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn a_torn_tail_ends_its_segment_and_loses_nothing_before_it() {
        let out = scratch("torn");
        let mut wal = Wal::open(&out, FsyncPolicy::Off).unwrap();
        for s in 0..3 {
            wal.append_batch(&batch(s)).unwrap();
        }
        let path = segment_path(&dir_of(&out), wal.segment());
        drop(wal);
        let len = std::fs::metadata(&path).unwrap().len();
        // Cut into the last record, as a kill mid-write would.
        let f = File::options().write(true).open(&path).unwrap();
        f.set_len(len - 3).unwrap();
        let (got, seen) = read_all(&out, 0);
        assert_eq!(got, vec![Record::Batch(batch(0)), Record::Batch(batch(1))]);
        assert_eq!(seen.torn, 1);
        // A flipped byte fails the CRC the same way.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[12] ^= 0xff;
        std::fs::write(&path, &bytes).unwrap();
        let (got, seen) = read_all(&out, 0);
        assert!(got.is_empty() && seen.torn == 1);
        std::fs::remove_dir_all(&out).unwrap();
    }

    #[test]
    fn policies_parse() {
        assert_eq!("always".parse::<FsyncPolicy>(), Ok(FsyncPolicy::Always));
        assert_eq!("interval".parse::<FsyncPolicy>(), Ok(FsyncPolicy::Interval));
        assert_eq!("off".parse::<FsyncPolicy>(), Ok(FsyncPolicy::Off));
        assert!("sometimes".parse::<FsyncPolicy>().is_err());
    }
}
