//! Append-only segment log: `[len u32][crc32 u32][payload]` records in numbered files.
//!
//! * A record is acknowledged to its sender only once it is in the log (written, and
//!   fsynced according to the policy).
//! * Opening the log reads every segment in order. A torn last record (a crash in the
//!   middle of a write) is detected by its length or CRC and cut off. A bad record
//!   anywhere else is reported as an error naming the file and offset; the valid part
//!   before it is kept, and the bytes after it are moved aside to `<file>.corrupt`.
//! * Segments whose items have all been evicted are deleted.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Largest record accepted when reading (guards against a corrupt length field).
pub const MAX_RECORD: u32 = 1 << 30;

#[derive(Debug, Error)]
pub enum LogError {
    #[error("replay log {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LogError + '_ {
    move |source| LogError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A problem found while reading the log back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Damage {
    /// The last record of the last segment was incomplete and was cut off.
    TornTail { file: PathBuf, offset: u64 },
    /// A bad record inside the log; what followed was moved to `moved_to`.
    Corrupt {
        file: PathBuf,
        offset: u64,
        moved_to: PathBuf,
    },
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Damage::TornTail { file, offset } => write!(
                f,
                "dropped a torn last record in {} at byte {offset}",
                file.display()
            ),
            Damage::Corrupt {
                file,
                offset,
                moved_to,
            } => write!(
                f,
                "corrupt record in {} at byte {offset}: kept the records before it, moved the rest to {}",
                file.display(),
                moved_to.display()
            ),
        }
    }
}

/// A segment file and the last item key written into it.
#[derive(Debug, Clone)]
struct Segment {
    path: PathBuf,
    number: u64,
    last_key: Option<u64>,
}

/// The writable log of one table.
pub struct SegmentLog {
    dir: PathBuf,
    segment_bytes: u64,
    segments: Vec<Segment>,
    writer: BufWriter<File>,
    written: u64,
    dirty: bool,
    background: Option<std::sync::mpsc::SyncSender<File>>,
}

/// A thread that fsyncs file handles handed to it, so that the `interval` policy never
/// stalls the table worker (a sync of a busy segment can take tens of milliseconds).
fn spawn_syncer() -> Option<std::sync::mpsc::SyncSender<File>> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<File>(1);
    std::thread::Builder::new()
        .name("replay-fsync".into())
        .spawn(move || {
            for f in rx {
                if let Err(e) = f.sync_data() {
                    tracing::error!("background fsync of the replay log failed: {e}");
                }
            }
        })
        .ok()?;
    Some(tx)
}

/// The segments [`SegmentLog::open`] found, read back one at a time by
/// [`Recovery::read_each`], so recovery holds one segment in memory, never the log.
pub struct Recovery {
    /// `(segment index, path, is the newest)` in log order.
    segments: Vec<(usize, PathBuf, bool)>,
}

/// Every record of a log at once (tests and tools on small logs).
#[derive(Debug, Default)]
pub struct Recovered {
    /// `(segment index, payload)` in log order.
    pub records: Vec<(usize, Vec<u8>)>,
    pub damage: Vec<Damage>,
}

impl Recovery {
    /// Hands every valid record, in log order, to `each(segment index, payload)`;
    /// repairs damage as it goes (a torn tail is cut, corruption moved aside) and
    /// returns what it found.
    pub fn read_each(self, mut each: impl FnMut(usize, &[u8])) -> Result<Vec<Damage>, LogError> {
        let mut damage = vec![];
        for (index, path, is_last) in self.segments {
            let (records, dmg) = read_segment(&path, is_last)?;
            for r in &records {
                each(index, r);
            }
            damage.extend(dmg);
        }
        Ok(damage)
    }

    /// Reads everything into memory.
    pub fn collect(self) -> Result<Recovered, LogError> {
        let mut records = vec![];
        let damage = self.read_each(|i, r| records.push((i, r.to_vec())))?;
        Ok(Recovered { records, damage })
    }
}

fn segment_name(number: u64) -> String {
    format!("seg-{number:010}.log")
}

impl SegmentLog {
    /// Opens (or creates) the log in `dir`; the returned [`Recovery`] reads back the
    /// records it already holds.
    pub fn open(dir: &Path, segment_bytes: u64) -> Result<(Self, Recovery), LogError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let mut numbers = vec![];
        for entry in std::fs::read_dir(dir).map_err(io(dir))? {
            let entry = entry.map_err(io(dir))?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if let Some(n) = name
                .strip_prefix("seg-")
                .and_then(|r| r.strip_suffix(".log"))
                .and_then(|n| n.parse::<u64>().ok())
            {
                numbers.push(n);
            }
        }
        numbers.sort_unstable();
        let mut segments = vec![];
        let mut to_read = vec![];
        let last_index = numbers.len().saturating_sub(1);
        for (i, &n) in numbers.iter().enumerate() {
            let path = dir.join(segment_name(n));
            let len = std::fs::metadata(&path).map_err(io(&path))?.len();
            if len == 0 {
                // An empty segment (a start with no inserts) holds nothing: remove it.
                std::fs::remove_file(&path).map_err(io(&path))?;
                continue;
            }
            to_read.push((segments.len(), path.clone(), i == last_index));
            segments.push(Segment {
                path,
                number: n,
                last_key: None,
            });
        }
        // Always start a fresh segment on open: the old ones stay immutable.
        let number = numbers.last().map(|n| n + 1).unwrap_or(0);
        let path = dir.join(segment_name(number));
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        segments.push(Segment {
            path,
            number,
            last_key: None,
        });
        Ok((
            Self {
                dir: dir.to_owned(),
                segment_bytes,
                segments,
                writer: BufWriter::with_capacity(1 << 20, file),
                written: 0,
                dirty: false,
                background: None,
            },
            Recovery { segments: to_read },
        ))
    }

    /// Notes that recovered segment `index` holds item keys up to `key`, so that it can
    /// be deleted once they are all evicted.
    pub fn set_last_key(&mut self, index: usize, key: u64) {
        if let Some(s) = self.segments.get_mut(index) {
            s.last_key = Some(s.last_key.map_or(key, |k| k.max(key)));
        }
    }

    /// Appends one record (buffered). Returns true when the segment is full and the
    /// caller should [`rotate`](Self::rotate) after committing.
    pub fn append(&mut self, payload: &[u8], key: Option<u64>) -> Result<bool, LogError> {
        let len = payload.len() as u32;
        let crc = crc32fast::hash(payload);
        let path = &self.segments.last().expect("one segment").path;
        self.writer
            .write_all(&len.to_le_bytes())
            .and_then(|_| self.writer.write_all(&crc.to_le_bytes()))
            .and_then(|_| self.writer.write_all(payload))
            .map_err(io(path))?;
        self.written += 8 + payload.len() as u64;
        self.dirty = true;
        if let Some(k) = key {
            self.segments.last_mut().expect("one segment").last_key = Some(k);
        }
        Ok(self.written >= self.segment_bytes)
    }

    /// Hands buffered records to the OS; with `sync`, also forces them to disk.
    pub fn commit(&mut self, sync: bool) -> Result<(), LogError> {
        let path = self.segments.last().expect("one segment").path.clone();
        self.writer.flush().map_err(io(&path))?;
        if sync && self.dirty {
            self.writer.get_ref().sync_data().map_err(io(&path))?;
            self.dirty = false;
        }
        Ok(())
    }

    /// Forces written data to disk.
    pub fn sync(&mut self) -> Result<(), LogError> {
        self.commit(true)
    }

    /// Hands the current segment to a background thread to fsync (the `interval`
    /// policy's timer); returns at once. Skipped while a previous sync still runs.
    pub fn sync_in_background(&mut self) -> Result<(), LogError> {
        self.commit(false)?;
        if !self.dirty {
            return Ok(());
        }
        if self.background.is_none() {
            self.background = spawn_syncer();
        }
        let path = self.segments.last().expect("one segment").path.clone();
        let handle = self.writer.get_ref().try_clone().map_err(io(&path))?;
        match self.background.as_ref().map(|tx| tx.try_send(handle)) {
            Some(Ok(())) => self.dirty = false,
            Some(Err(std::sync::mpsc::TrySendError::Full(_))) => {}
            _ => self.sync()?,
        }
        Ok(())
    }

    /// Closes the current segment and starts the next one.
    pub fn rotate(&mut self) -> Result<(), LogError> {
        self.commit(true)?;
        let number = self.segments.last().expect("one segment").number + 1;
        let path = self.dir.join(segment_name(number));
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        self.writer = BufWriter::with_capacity(1 << 20, file);
        self.written = 0;
        self.segments.push(Segment {
            path,
            number,
            last_key: None,
        });
        Ok(())
    }

    /// Deletes closed segments whose every item key is below `oldest_live_key`
    /// (segments without items go too: each segment starts with the anchors it needs).
    pub fn drop_evicted(&mut self, oldest_live_key: u64) -> Result<usize, LogError> {
        let mut removed = 0;
        while self.segments.len() > 1 {
            let s = &self.segments[0];
            match s.last_key {
                None => {
                    std::fs::remove_file(&s.path).map_err(io(&s.path))?;
                    self.segments.remove(0);
                    removed += 1;
                }
                Some(k) if k < oldest_live_key => {
                    std::fs::remove_file(&s.path).map_err(io(&s.path))?;
                    self.segments.remove(0);
                    removed += 1;
                }
                _ => break,
            }
        }
        Ok(removed)
    }

    /// Number of segment files.
    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }
}

/// Reads one segment. On the last segment, a bad tail is torn (cut off); elsewhere it is
/// corruption (moved aside).
fn read_segment(path: &Path, is_last: bool) -> Result<(Vec<Vec<u8>>, Vec<Damage>), LogError> {
    let mut bytes = vec![];
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(io(path))?;
    let mut records = vec![];
    let mut off = 0usize;
    let bad_at = loop {
        if off == bytes.len() {
            break None;
        }
        if bytes.len() - off < 8 {
            break Some((off, true));
        }
        let len = u32::from_le_bytes(bytes[off..off + 4].try_into().expect("4 bytes"));
        let crc = u32::from_le_bytes(bytes[off + 4..off + 8].try_into().expect("4 bytes"));
        let end = off + 8 + len as usize;
        if len > MAX_RECORD || end > bytes.len() {
            // Runs past the end of the file: torn if nothing valid could follow.
            break Some((off, true));
        }
        let payload = &bytes[off + 8..end];
        if crc32fast::hash(payload) != crc {
            break Some((off, end == bytes.len()));
        }
        records.push(payload.to_vec());
        off = end;
    };
    let mut damage = vec![];
    if let Some((offset, reaches_end)) = bad_at {
        if is_last && reaches_end {
            truncate(path, offset as u64)?;
            damage.push(Damage::TornTail {
                file: path.to_owned(),
                offset: offset as u64,
            });
        } else {
            let moved_to = path.with_extension(format!("log.corrupt-{offset}"));
            std::fs::write(&moved_to, &bytes[offset..]).map_err(io(&moved_to))?;
            truncate(path, offset as u64)?;
            damage.push(Damage::Corrupt {
                file: path.to_owned(),
                offset: offset as u64,
                moved_to,
            });
        }
    }
    Ok((records, damage))
}

fn truncate(path: &Path, len: u64) -> Result<(), LogError> {
    let f = OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(io(path))?;
    f.set_len(len).map_err(io(path))?;
    let mut f = f;
    f.seek(SeekFrom::End(0)).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_records(dir: &Path, n: usize, segment_bytes: u64) {
        let (mut log, rec) = SegmentLog::open(dir, segment_bytes).unwrap();
        assert!(rec.collect().unwrap().records.is_empty());
        for i in 0..n {
            let full = log.append(&[i as u8; 100], Some(i as u64)).unwrap();
            log.commit(false).unwrap();
            if full {
                log.rotate().unwrap();
            }
        }
        log.commit(true).unwrap();
    }

    #[test]
    fn records_come_back_in_order_across_segments() {
        let d = tempfile::tempdir().unwrap();
        write_records(d.path(), 50, 1000);
        let (log, rec) = SegmentLog::open(d.path(), 1000).unwrap();
        let rec = rec.collect().unwrap();
        assert!(rec.damage.is_empty());
        assert_eq!(rec.records.len(), 50);
        for (i, (_, r)) in rec.records.iter().enumerate() {
            assert_eq!(r, &vec![i as u8; 100]);
        }
        assert!(log.segment_count() > 4);
    }

    #[test]
    fn a_torn_last_record_is_cut_off() {
        let d = tempfile::tempdir().unwrap();
        write_records(d.path(), 5, 1 << 20);
        let seg = d.path().join(segment_name(0));
        let len = std::fs::metadata(&seg).unwrap().len();
        // Half a record: a crash during the write.
        let f = OpenOptions::new().write(true).open(&seg).unwrap();
        f.set_len(len - 30).unwrap();
        // Open with only that segment present (the one `write_records` created is empty
        // and later): simulate a crash before any rotation by removing newer files.
        for e in std::fs::read_dir(d.path()).unwrap() {
            let p = e.unwrap().path();
            if p != seg {
                std::fs::remove_file(p).unwrap();
            }
        }
        let (_log, rec) = SegmentLog::open(d.path(), 1 << 20).unwrap();
        let rec = rec.collect().unwrap();
        assert_eq!(rec.records.len(), 4);
        assert!(matches!(
            rec.damage[..],
            [Damage::TornTail { offset: 432, .. }]
        ));
        assert_eq!(std::fs::metadata(&seg).unwrap().len(), 432);
    }

    #[test]
    fn corruption_in_the_middle_is_named_and_the_valid_part_kept() {
        let d = tempfile::tempdir().unwrap();
        write_records(d.path(), 10, 1 << 20);
        let seg = d.path().join(segment_name(0));
        let mut bytes = std::fs::read(&seg).unwrap();
        bytes[3 * 108 + 8 + 5] ^= 0xff; // flip a payload byte of record 3
        std::fs::write(&seg, &bytes).unwrap();
        let (_log, rec) = SegmentLog::open(d.path(), 1 << 20).unwrap();
        let rec = rec.collect().unwrap();
        assert_eq!(rec.records.len(), 3);
        match &rec.damage[..] {
            [
                Damage::Corrupt {
                    file,
                    offset,
                    moved_to,
                },
            ] => {
                assert_eq!(file, &seg);
                assert_eq!(*offset, 324);
                assert_eq!(std::fs::read(moved_to).unwrap().len(), 7 * 108);
                assert!(rec.damage[0].to_string().contains("seg-0000000000.log"));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn evicted_segments_are_deleted() {
        let d = tempfile::tempdir().unwrap();
        let (mut log, _) = SegmentLog::open(d.path(), 250).unwrap();
        for i in 0..10u64 {
            if log.append(&[0; 100], Some(i)).unwrap() {
                log.rotate().unwrap();
            }
        }
        let before = log.segment_count();
        // Segments hold keys {0,1,2}, {3,4,5}, ...; evicting keys < 6 drops two.
        assert_eq!(log.drop_evicted(6).unwrap(), 2);
        assert_eq!(log.segment_count(), before - 2);
    }
}
