//! The split of the GPU neighbour list into chunks, so that no binding exceeds the adapter's
//! per-binding limit (lavapipe allows 128 MiB: one list of 16 entries a particle fits only
//! 262,144 particles).
//!
//! Chunk c holds the lists of particles `c·chunk_len .. min((c + 1)·chunk_len, N)` in its own
//! pair of entry buffers (the current list and the one a rebuild fills), each of `capacity`
//! entries; the CSR offsets stay in one buffer but are local to the chunk: chunk c's
//! `count + 1` offsets start at slot `c·(chunk_len + 1)`, so particle i of chunk c has its row
//! at `offsets[i + c] .. offsets[i + c + 1]`. With one chunk (`chunk_len = N`) this is the
//! plain CSR list. The kernels that read or write the list (neighbours, forces, swell) run
//! once per chunk with that chunk's buffers bound (shaders/types.wgsl, `ListParams`); a
//! particle's partners may lie in any chunk, since only particle arrays are read for them.
//!
//! [`ListLayout::fit`] chooses the split, [`split`] and [`join`] move a plain CSR list into
//! and out of it (upload, read-back and re-layout when the list outgrows its buffers).

use crate::error::{Error, Result};

/// How the list of `n` particles is split (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ListLayout {
    /// Particles.
    pub n: u32,
    /// Particles per chunk (the last chunk may hold fewer).
    pub chunk_len: u32,
    /// Chunks.
    pub chunks: u32,
    /// Entries each chunk's buffers hold.
    pub capacity: u32,
}

impl ListLayout {
    /// The particles of chunk `c`: (first, count).
    pub fn chunk(&self, c: u32) -> (u32, u32) {
        let first = c * self.chunk_len;
        (first, self.chunk_len.min(self.n - first))
    }

    /// The offset slot of chunk `c`'s first particle.
    pub fn slot(&self, c: u32) -> u32 {
        c * (self.chunk_len + 1)
    }

    /// The longest chunk list of the plain CSR list `offsets` (n + 1 values) under this
    /// split.
    pub fn longest(&self, offsets: &[u32]) -> u32 {
        (0..self.chunks)
            .map(|c| {
                let (first, count) = self.chunk(c);
                offsets[(first + count) as usize] - offsets[first as usize]
            })
            .max()
            .unwrap_or(0)
    }

    /// Offset slots of the whole list (`n + chunks`).
    pub fn slots(&self) -> usize {
        self.n as usize + self.chunks as usize
    }

    /// A layout for `n` particles whose lists are `offsets` (plain CSR, `n + 1` values), with
    /// room for `per_particle` entries a particle (the growth room included) and at most
    /// `max_entries` entries in one chunk's buffer. One chunk when the whole list fits one
    /// binding; otherwise the most particles a chunk can take at that density, shortened
    /// until the longest chunk of `offsets` fits too. Each chunk's capacity is at least its
    /// particles + 1 (as the single list always was) and at least its longest current list.
    pub fn fit(n: u32, offsets: &[u32], per_particle: f64, max_entries: u64) -> Result<ListLayout> {
        if offsets.len() != n as usize + 1 {
            return Err(Error::Run(format!(
                "a list of {} offsets for {n} particles (needs n + 1)",
                offsets.len()
            )));
        }
        let max_entries = max_entries.min(u32::MAX as u64);
        let want = |particles: u32| (per_particle * particles as f64).ceil() as u64;
        let mut chunk_len = if want(n).max(n as u64 + 1) <= max_entries {
            n.max(1)
        } else {
            ((max_entries as f64 / per_particle.max(1.0)) as u32)
                .min(n)
                .max(1)
        };
        loop {
            let chunks = n.div_ceil(chunk_len).max(1);
            let trial = ListLayout {
                n,
                chunk_len,
                chunks,
                capacity: 0,
            };
            let longest = trial.longest(offsets) as u64;
            let capacity = want(chunk_len)
                .max(chunk_len as u64 + 1)
                .max(longest)
                .min(max_entries);
            if longest <= capacity && (chunk_len as u64) < capacity {
                return Ok(ListLayout {
                    n,
                    chunk_len,
                    chunks,
                    capacity: capacity as u32,
                });
            }
            if chunk_len == 1 {
                return Err(Error::Run(format!(
                    "one particle's neighbour list ({longest} entries) exceeds the adapter's \
                     largest storage binding ({max_entries} entries)"
                )));
            }
            // Shorter chunks in proportion to how far the longest one is over.
            let shorter = (chunk_len as f64 * capacity as f64 / longest.max(1) as f64) as u32;
            chunk_len = shorter.clamp(1, chunk_len - 1);
        }
    }
}

/// Splits a plain CSR list (`offsets`, n + 1 values, and `entries`) into `layout`'s chunks:
/// the chunk-local offsets of every slot and each chunk's entries, padded with `T::default()`
/// to the chunk capacity.
pub fn split<T: Clone + Default>(
    layout: &ListLayout,
    offsets: &[u32],
    entries: &[T],
) -> (Vec<u32>, Vec<Vec<T>>) {
    let mut slots = Vec::with_capacity(layout.slots());
    let mut chunks = Vec::with_capacity(layout.chunks as usize);
    for c in 0..layout.chunks {
        let (first, count) = layout.chunk(c);
        let (first, last) = (first as usize, (first + count) as usize);
        let base = offsets[first];
        slots.extend(offsets[first..=last].iter().map(|k| k - base));
        let mut own = entries[base as usize..offsets[last] as usize].to_vec();
        own.resize(layout.capacity as usize, T::default());
        chunks.push(own);
    }
    (slots, chunks)
}

/// The plain CSR list (n + 1 offsets, the entries in particle order) of a chunked one:
/// the inverse of [`split`] (the padding dropped).
pub fn join<T: Clone>(layout: &ListLayout, slots: &[u32], chunks: &[Vec<T>]) -> (Vec<u32>, Vec<T>) {
    let mut offsets = Vec::with_capacity(layout.n as usize + 1);
    let mut entries = Vec::new();
    for c in 0..layout.chunks {
        let (_, count) = layout.chunk(c);
        let s = layout.slot(c) as usize;
        let base = entries.len() as u32;
        offsets.extend(slots[s..s + count as usize].iter().map(|k| base + k));
        entries.extend_from_slice(&chunks[c as usize][..slots[s + count as usize] as usize]);
    }
    offsets.push(entries.len() as u32);
    (offsets, entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CSR list of `lengths.len()` particles with entries numbering themselves.
    fn csr(lengths: &[u32]) -> (Vec<u32>, Vec<u32>) {
        let mut offsets = vec![0];
        for l in lengths {
            offsets.push(offsets.last().unwrap() + l);
        }
        let total = *offsets.last().unwrap();
        (offsets, (0..total).collect())
    }

    #[test]
    fn a_list_that_fits_one_binding_is_one_plain_chunk() {
        let (offsets, entries) = csr(&[3, 0, 5, 2]);
        let layout = ListLayout::fit(4, &offsets, 12.5, 1000).unwrap();
        assert_eq!(
            layout,
            ListLayout {
                n: 4,
                chunk_len: 4,
                chunks: 1,
                capacity: 50
            }
        );
        let (slots, chunks) = split(&layout, &offsets, &entries);
        // The plain CSR offsets, the entries padded to the capacity.
        assert_eq!(slots, offsets);
        assert_eq!(chunks[0][..10], entries[..]);
        assert_eq!(chunks[0].len(), 50);
    }

    #[test]
    fn a_long_list_is_split_so_that_each_chunk_fits_and_joins_back_unchanged() {
        // 10 particles of 4 entries, 5 a particle wanted, 16 entries a binding: 3 particles
        // a chunk (15 entries), 4 chunks, the last of one particle.
        let (offsets, entries) = csr(&[4; 10]);
        let layout = ListLayout::fit(10, &offsets, 5.0, 16).unwrap();
        assert_eq!(
            (layout.chunk_len, layout.chunks, layout.capacity),
            (3, 4, 15)
        );
        assert_eq!(layout.chunk(3), (9, 1));
        assert_eq!(layout.slots(), 14);
        assert_eq!(layout.longest(&offsets), 12);
        let (slots, chunks) = split(&layout, &offsets, &entries);
        assert_eq!(slots, [0, 4, 8, 12, 0, 4, 8, 12, 0, 4, 8, 12, 0, 4]);
        assert_eq!(chunks[1][..12], entries[12..24]);
        // Particle 4 (chunk 1) has its row at slots 4 + 1 and 4 + 2.
        let s = 4 + 1;
        assert_eq!(
            &chunks[1][slots[s] as usize..slots[s + 1] as usize],
            &entries[16..20]
        );
        assert_eq!(join(&layout, &slots, &chunks), (offsets, entries));
    }

    #[test]
    fn a_chunk_denser_than_the_mean_gets_shorter_chunks() {
        // The first half of the particles has 10 entries each, the rest none: at the mean
        // density (5 + growth) chunks of 16 / 6 = 2 particles would hold 20 entries.
        let mut lengths = vec![10; 4];
        lengths.extend([0; 4]);
        let (offsets, entries) = csr(&lengths);
        let layout = ListLayout::fit(8, &offsets, 6.0, 16).unwrap();
        assert_eq!(layout.chunk_len, 1, "{layout:?}");
        assert!(layout.capacity >= 10 && layout.capacity <= 16);
        let (slots, chunks) = split(&layout, &offsets, &entries);
        assert_eq!(join(&layout, &slots, &chunks), (offsets, entries));
    }

    #[test]
    fn a_particle_whose_own_list_exceeds_a_binding_is_refused() {
        let (offsets, _) = csr(&[2, 40, 2]);
        let e = ListLayout::fit(3, &offsets, 20.0, 16)
            .unwrap_err()
            .to_string();
        assert!(e.contains("40 entries") && e.contains("16 entries"), "{e}");
    }

    #[test]
    fn split_and_join_are_inverse_for_every_chunk_length() {
        let (offsets, entries) = csr(&[1, 7, 0, 0, 3, 9, 2, 5, 0, 4, 6]);
        for chunk_len in 1..=11 {
            let chunks = 11u32.div_ceil(chunk_len);
            let layout = ListLayout {
                n: 11,
                chunk_len,
                chunks,
                capacity: 40,
            };
            let (slots, parts) = split(&layout, &offsets, &entries);
            assert_eq!(slots.len(), layout.slots());
            assert_eq!(parts.len(), chunks as usize);
            assert_eq!(
                join(&layout, &slots, &parts),
                (offsets.clone(), entries.clone())
            );
        }
    }
}
