//! What a run has read of its input, by content: the xxh3 of the input's
//! bytes from its first row on, extended while rows are read in order (a
//! first pass reads them all so), so that a checkpoint can record it and a
//! resumed run can check that the input still holds those bytes. An input
//! edited in place with its modification time put back (which the
//! identity's sampled fingerprint misses unless the edit hits a sample)
//! is then refused instead of resumed into a file that mixes two inputs.

use std::sync::Mutex;

use xxhash_rust::xxh3::Xxh3;

/// Rows read in order from the first, and their bytes' running hash.
pub struct ReadDigest {
    state: Mutex<(usize, Xxh3)>,
}

/// How far a run read its input in order, and the hash of those bytes:
/// what a checkpoint records.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ContentRead {
    pub rows: usize,
    pub xxh3: u64,
}

impl Default for ReadDigest {
    fn default() -> Self {
        ReadDigest {
            state: Mutex::new((0, Xxh3::new())),
        }
    }
}

impl ReadDigest {
    /// Rows `first ..` whose bytes are `bytes` were read: hashed if they
    /// continue what was read in order so far.
    pub fn read(&self, first: usize, rows: usize, bytes: &[u8]) {
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        if state.0 == first {
            state.1.update(bytes);
            state.0 += rows;
        }
    }

    /// What has been read in order so far.
    pub fn so_far(&self) -> ContentRead {
        let state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        ContentRead {
            rows: state.0,
            xxh3: state.1.digest(),
        }
    }

    /// Hashes the first `rows` rows afresh (`bytes`: theirs, read now) and
    /// continues from there: a resumed run's digest goes on from where the
    /// interrupted run's stood. Returns what the input holds now.
    pub fn restart_at(&self, rows: usize, bytes: &[u8]) -> ContentRead {
        let mut hasher = Xxh3::new();
        // in pieces, as the pages come: one pass over the bytes
        for piece in bytes.chunks(8 << 20) {
            hasher.update(piece);
        }
        let now = ContentRead {
            rows,
            xxh3: hasher.digest(),
        };
        *self.state.lock().unwrap_or_else(|e| e.into_inner()) = (rows, hasher);
        now
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_digest_follows_reads_in_order_only() {
        let d = ReadDigest::default();
        d.read(0, 2, b"abcd");
        d.read(5, 1, b"zz"); // out of order: not part of it
        d.read(2, 1, b"ef");
        let so_far = d.so_far();
        assert_eq!(so_far.rows, 3);
        assert_eq!(so_far.xxh3, xxhash_rust::xxh3::xxh3_64(b"abcdef"));
        let again = ReadDigest::default();
        assert_eq!(again.restart_at(3, b"abcdef"), so_far);
        again.read(3, 1, b"gh");
        assert_eq!(again.so_far().xxh3, xxhash_rust::xxh3::xxh3_64(b"abcdefgh"));
    }
}
