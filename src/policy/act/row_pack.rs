//! A batch's kept tokens as one `(R, D)` matrix, for the VAE encoder in training: its padded
//! actions are masked as keys in every layer and only the cls token's output is read, so no
//! kept token depends on a padded one and the padded rows can be left out of every row-wise
//! part (projections, feed-forward, norms, dropout). Attention's core still sees `(B, S, D)`:
//! the kept rows are spread back into it with zeros in the padded places.
//!
//! Dropout masks are drawn for the whole `(B, S, ·)` tensor, as the unpacked layer draws
//! them, and the kept rows' factors picked out: the packed pass gets the same masks, and
//! leaves the generator where the unpacked pass would.

use candle_core::{DType, Result, Tensor};

use super::layers::{additive_mask, Ctx};

/// Which rows of a `(B, S)` batch of tokens are kept.
#[derive(Debug, Clone)]
pub struct RowPack {
    batch: usize,
    seq: usize,
    /// Leading tokens every sample keeps.
    lead: usize,
    /// The kept rows of the flattened `B·S` tokens, in order.
    kept: Vec<usize>,
    /// `kept` as an index tensor.
    index: Tensor,
    /// The rows left out as an additive key-padding mask `(B, 1, 1, S)`.
    key_mask: Tensor,
}

impl RowPack {
    /// `drop[b][s]`: token `s` of sample `b` is left out. Every sample keeps its first
    /// `lead` tokens (checked), which [`RowPack::leading`] reads.
    pub fn new(drop: &[Vec<bool>], lead: usize, dev: &candle_core::Device) -> Result<RowPack> {
        let batch = drop.len();
        let seq = drop.first().map_or(0, Vec::len);
        let mut kept = Vec::with_capacity(batch * seq);
        for (b, row) in drop.iter().enumerate() {
            if row.len() != seq || row.iter().take(lead).any(|&d| d) || seq < lead {
                return Err(candle_core::Error::Msg(format!(
                    "row pack: sample {b} has {} tokens (expected {seq}) or drops one of its \
                     first {lead}",
                    row.len()
                )));
            }
            kept.extend((0..seq).filter(|&s| !row[s]).map(|s| b * seq + s));
        }
        let idx: Vec<u32> = kept.iter().map(|&r| r as u32).collect();
        let index = Tensor::from_vec(idx, kept.len(), dev)?;
        Ok(RowPack {
            batch,
            seq,
            lead,
            kept,
            index,
            key_mask: additive_mask(drop, dev)?,
        })
    }

    /// Rows kept, R.
    pub fn rows(&self) -> usize {
        self.kept.len()
    }

    /// Samples, B.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The rows left out as an additive key-padding mask `(B, 1, 1, S)`
    /// ([`additive_mask`]): attention over the spread-back batch ignores them.
    pub fn key_mask(&self) -> &Tensor {
        &self.key_mask
    }

    /// Whether any row is left out.
    pub fn drops_any(&self) -> bool {
        self.kept.len() < self.batch * self.seq
    }

    /// `(B, S, D)` → its kept rows `(R, D)`.
    pub fn pack(&self, x: &Tensor) -> Result<Tensor> {
        x.flatten_to(1)?.index_select(&self.index, 0)
    }

    /// `(R, D)` → `(B, S, D)`, zeros in the rows left out.
    pub fn unpack(&self, x: &Tensor) -> Result<Tensor> {
        let d = x.dim(1)?;
        Tensor::zeros((self.batch * self.seq, d), x.dtype(), x.device())?
            .index_add(&self.index, x, 0)?
            .reshape((self.batch, self.seq, d))
    }

    /// The first `rows` tokens of every sample from the packed `(R, D)`, as `(B·rows, D)`
    /// (sample-major, the order of a `(B, rows, D)` tensor).
    pub fn leading(&self, x: &Tensor, rows: usize) -> Result<Tensor> {
        if rows > self.lead {
            return Err(candle_core::Error::Msg(format!(
                "row pack: {rows} leading rows asked of a pack that keeps {}",
                self.lead
            )));
        }
        let mut idx = Vec::with_capacity(self.batch * rows);
        let mut at = 0usize;
        for b in 0..self.batch {
            idx.extend((at..at + rows).map(|r| r as u32));
            at += self.kept[at..]
                .iter()
                .take_while(|&&r| r / self.seq == b)
                .count();
        }
        let idx = Tensor::from_vec(idx, self.batch * rows, x.device())?;
        x.index_select(&idx, 0)
    }

    /// The inverted-dropout mask of a packed `(R, W)`: the kept rows of the mask the
    /// unpacked `(B, S, W)` would get (`None`: nothing dropped).
    pub fn dropout_mask(&self, x: &Tensor, ctx: &mut Ctx) -> Result<Option<Vec<f32>>> {
        let w = x.dim(1)?;
        Ok(ctx.dropout_mask(self.batch * self.seq * w).map(|full| {
            let mut mask = Vec::with_capacity(self.kept.len() * w);
            for &r in &self.kept {
                mask.extend_from_slice(&full[r * w..(r + 1) * w]);
            }
            mask
        }))
    }

    /// A constant `(1 or B, S, D)` table (positions) packed to `(R, D)`.
    pub fn pack_constant(&self, table: &Tensor) -> Result<Tensor> {
        let (_, s, d) = table.dims3()?;
        let t = table
            .to_dtype(DType::F32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let per_sample = table.dim(0)? > 1;
        let mut out = Vec::with_capacity(self.kept.len() * d);
        for &r in &self.kept {
            let row = if per_sample { r } else { r % s };
            out.extend_from_slice(&t[row * d..(row + 1) * d]);
        }
        Tensor::from_vec(out, (self.kept.len(), d), table.device())?.to_dtype(table.dtype())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::kernels::Kernels;
    use candle_core::Device;
    use rand::RngCore;

    fn pack() -> RowPack {
        let drop = vec![
            vec![false, false, false, true],
            vec![false, false, true, true],
            vec![false, false, false, false],
        ];
        RowPack::new(&drop, 2, &Device::Cpu).unwrap()
    }

    /// The first value of every row of a 2-D tensor.
    fn first_column(t: &Tensor) -> Vec<f32> {
        t.narrow(1, 0, 1)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn pack_unpack_and_leading_move_the_right_rows() {
        let p = pack();
        assert_eq!(p.rows(), 9);
        assert!(p.drops_any());
        let x = Tensor::arange(0f32, 24.0, &Device::Cpu)
            .unwrap()
            .reshape((3, 4, 2))
            .unwrap();
        let packed = p.pack(&x).unwrap();
        let firsts = first_column(&packed);
        assert_eq!(firsts, [0., 2., 4., 8., 10., 16., 18., 20., 22.]);
        let back = p.unpack(&packed).unwrap();
        let expect: Vec<f32> = (0..24)
            .map(|i| {
                if [6, 7, 12, 13, 14, 15].contains(&i) {
                    0.0
                } else {
                    i as f32
                }
            })
            .collect();
        assert_eq!(
            back.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            expect
        );
        let lead = p.leading(&packed, 2).unwrap();
        let lead = first_column(&lead);
        assert_eq!(lead, [0., 2., 8., 10., 16., 18.]);
        let table = Tensor::arange(0f32, 8.0, &Device::Cpu)
            .unwrap()
            .reshape((1, 4, 2))
            .unwrap();
        let pos = p.pack_constant(&table).unwrap();
        let pos = first_column(&pos);
        assert_eq!(pos, [0., 2., 4., 0., 2., 0., 2., 4., 6.]);
    }

    #[test]
    fn packed_dropout_takes_the_kept_rows_of_the_whole_mask() {
        let p = pack();
        let x = Tensor::ones((p.rows(), 5), DType::F32, &Device::Cpu).unwrap();
        let mut a = Ctx::training(0.4, 3);
        let mut b = Ctx::training(0.4, 3);
        let got: Vec<f32> = a
            .dropout(Kernels::Cpu, &x, Some(&p))
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let full = b.dropout_mask(3 * 4 * 5).unwrap();
        let expect: Vec<f32> = p
            .kept
            .iter()
            .flat_map(|&r| full[r * 5..(r + 1) * 5].to_vec())
            .collect();
        assert_eq!(got, expect);
        assert!(got.contains(&0.0) && got.iter().any(|&f| f > 1.0));
        assert_eq!(a.rng.next_u64(), b.rng.next_u64(), "generator left behind");
    }

    #[test]
    fn a_dropped_leading_token_is_an_error() {
        let drop = vec![vec![false, true, false]];
        assert!(RowPack::new(&drop, 2, &Device::Cpu).is_err());
        assert!(RowPack::new(&[vec![false; 3], vec![false; 2]], 1, &Device::Cpu).is_err());
    }
}
