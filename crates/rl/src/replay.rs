//! Fixed-capacity replay of packed joint transitions.
//!
//! One contiguous `Vec<f32>` of rows laid out by [`TransitionLayout`], written as a ring (the
//! oldest row is overwritten once full). Sampling draws uniform row indices and gathers the
//! fields into a preallocated [`Batch`]: no allocation per transition or per sample.
//! `save`/`load` write a small header then the raw little-endian f32 rows.

use std::io::{Read, Write};
use std::path::Path;

use rand::Rng;

use crate::RlError;
use crate::api::TransitionLayout;

const MAGIC: &[u8; 8] = b"UAVRPLY1";

pub struct Replay {
    layout: TransitionLayout,
    capacity: usize,
    data: Vec<f32>,
    /// Next row to write.
    head: usize,
    len: usize,
    /// Rows inserted over the buffer's life (not capped by capacity).
    inserted: u64,
}

/// A sampled mini-batch, batch-major: `states [B, S]`, `actions [B, agents*act]`,
/// `rewards [B, agents]`, `next_states [B, S]`.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    pub size: usize,
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_states: Vec<f32>,
}

impl Batch {
    pub fn new(layout: TransitionLayout, size: usize) -> Self {
        Self {
            size,
            states: vec![0.0; size * layout.state_dim],
            actions: vec![0.0; size * layout.agents * layout.action_dim],
            rewards: vec![0.0; size * layout.agents],
            next_states: vec![0.0; size * layout.state_dim],
        }
    }
}

impl Replay {
    /// The buffer grows up to `capacity` rows as data arrives (no 10⁶-row allocation up front
    /// for short runs), then stays fixed.
    pub fn new(layout: TransitionLayout, capacity: usize) -> Result<Self, RlError> {
        if capacity == 0 {
            return Err(RlError::Config("replay capacity must be positive".into()));
        }
        Ok(Self {
            layout,
            capacity,
            data: Vec::new(),
            head: 0,
            len: 0,
            inserted: 0,
        })
    }

    pub fn len(&self) -> usize {
        self.len
    }
    pub fn inserted(&self) -> u64 {
        self.inserted
    }

    /// Row `i` (0 = oldest still stored is not implied; physical index).
    pub fn row(&self, i: usize) -> &[f32] {
        let w = self.layout.width();
        &self.data[i * w..(i + 1) * w]
    }

    /// Append packed rows (`rows.len()` a multiple of the row width); returns how many.
    pub fn insert(&mut self, rows: &[f32]) -> Result<usize, RlError> {
        let w = self.layout.width();
        if !rows.len().is_multiple_of(w) {
            return Err(RlError::Shape(format!(
                "{} values is not a multiple of the row width {w}",
                rows.len()
            )));
        }
        if rows.iter().any(|x| !x.is_finite()) {
            return Err(RlError::Shape("transition rows contain NaN or inf".into()));
        }
        for row in rows.chunks_exact(w) {
            let start = self.head * w;
            if start == self.data.len() {
                self.data.extend_from_slice(row);
            } else {
                self.data[start..start + w].copy_from_slice(row);
            }
            self.head = (self.head + 1) % self.capacity;
            self.len = (self.len + 1).min(self.capacity);
        }
        self.inserted += (rows.len() / w) as u64;
        Ok(rows.len() / w)
    }

    /// Fill `batch` with `batch.size` rows drawn uniformly with replacement.
    pub fn sample(&self, rng: &mut impl Rng, batch: &mut Batch) -> Result<(), RlError> {
        if self.len == 0 {
            return Err(RlError::Shape("cannot sample an empty replay".into()));
        }
        let l = self.layout;
        let (s, na, a) = (l.state_dim, l.agents * l.action_dim, l.agents);
        for i in 0..batch.size {
            let row = self.row(rng.random_range(0..self.len));
            batch.states[i * s..(i + 1) * s].copy_from_slice(&row[l.state()]);
            batch.actions[i * na..(i + 1) * na].copy_from_slice(&row[l.actions()]);
            batch.rewards[i * a..(i + 1) * a].copy_from_slice(&row[l.rewards()]);
            batch.next_states[i * s..(i + 1) * s].copy_from_slice(&row[l.next_state()]);
        }
        Ok(())
    }

    /// Header (magic, width, capacity, head, len, inserted) then `len` raw f32 rows.
    pub fn save(&self, path: &Path) -> Result<(), RlError> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        f.write_all(MAGIC)?;
        for v in [
            self.layout.width() as u64,
            self.capacity as u64,
            self.head as u64,
            self.len as u64,
            self.inserted,
        ] {
            f.write_all(&v.to_le_bytes())?;
        }
        for x in &self.data[..self.len * self.layout.width()] {
            f.write_all(&x.to_le_bytes())?;
        }
        f.flush()?;
        Ok(())
    }

    /// Restore from `save`; the row width must match this buffer's layout. A smaller capacity
    /// than the saved one is refused (rows would be lost).
    pub fn load(&mut self, path: &Path) -> Result<(), RlError> {
        let bad = |reason: String| RlError::Checkpoint {
            path: path.display().to_string(),
            reason,
        };
        let mut f = std::io::BufReader::new(std::fs::File::open(path)?);
        let mut magic = [0u8; 8];
        f.read_exact(&mut magic)?;
        if &magic != MAGIC {
            return Err(bad("not a uavirs replay file".into()));
        }
        let mut hdr = [0u64; 5];
        for h in &mut hdr {
            let mut b = [0u8; 8];
            f.read_exact(&mut b)?;
            *h = u64::from_le_bytes(b);
        }
        let [width, capacity, head, len, inserted] = hdr.map(|x| x as usize);
        let w = self.layout.width();
        if width != w {
            return Err(bad(format!("row width {width}, expected {w}")));
        }
        if capacity > self.capacity || len > capacity || head >= capacity.max(1) {
            return Err(bad(format!(
                "saved capacity {capacity} (len {len}) does not fit capacity {}",
                self.capacity
            )));
        }
        let mut bytes = vec![0u8; len * w * 4];
        f.read_exact(&mut bytes)?;
        self.data = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        self.len = len;
        // A full ring of the same capacity resumes at its head; otherwise append after len.
        self.head = if len == self.capacity { head } else { len };
        self.inserted = inserted as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn layout() -> TransitionLayout {
        TransitionLayout {
            state_dim: 3,
            agents: 2,
            action_dim: 2,
        }
    }

    fn row(v: f32) -> Vec<f32> {
        vec![v; layout().width()]
    }

    #[test]
    fn ring_overwrites_oldest() {
        let mut r = Replay::new(layout(), 3).unwrap();
        for i in 0..5 {
            r.insert(&row(i as f32)).unwrap();
        }
        assert_eq!(r.len(), 3);
        assert_eq!(r.inserted(), 5);
        let mut firsts: Vec<f32> = (0..3).map(|i| r.row(i)[0]).collect();
        firsts.sort_by(f32::total_cmp);
        assert_eq!(firsts, vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn sample_gathers_fields_of_one_row() {
        let l = layout();
        let mut r = Replay::new(l, 10).unwrap();
        for i in 0..4 {
            let w = l.width();
            let data: Vec<f32> = (0..w).map(|j| (i * 100 + j) as f32).collect();
            r.insert(&data).unwrap();
        }
        let mut b = Batch::new(l, 16);
        r.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1), &mut b)
            .unwrap();
        for i in 0..16 {
            let base = b.states[i * 3];
            assert_eq!(b.actions[i * 4], base + l.actions().start as f32);
            assert_eq!(b.rewards[i * 2 + 1], base + (l.rewards().start + 1) as f32);
            assert_eq!(
                b.next_states[i * 3 + 2],
                base + (l.next_state().start + 2) as f32
            );
        }
    }

    #[test]
    fn rejects_bad_rows() {
        let mut r = Replay::new(layout(), 3).unwrap();
        assert!(r.insert(&[1.0; 5]).is_err());
        let mut bad = row(0.0);
        bad[1] = f32::NAN;
        assert!(r.insert(&bad).is_err());
        assert_eq!(r.len(), 0);
    }

    #[test]
    fn save_load_round_trip() {
        let dir = std::env::temp_dir().join(format!("uavirs-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("replay.bin");
        let mut r = Replay::new(layout(), 4).unwrap();
        for i in 0..6 {
            r.insert(&row(i as f32)).unwrap();
        }
        r.save(&path).unwrap();
        let mut back = Replay::new(layout(), 4).unwrap();
        back.load(&path).unwrap();
        assert_eq!(back.len(), 4);
        assert_eq!(back.inserted(), 6);
        assert_eq!(back.data, r.data);
        back.insert(&row(9.0)).unwrap();
        r.insert(&row(9.0)).unwrap();
        assert_eq!(back.data, r.data);
        std::fs::remove_dir_all(&dir).ok();
    }
}
