//! The binary framing of snapshots ([`crate::service::snapshot`]): little-endian
//! integers, `f64` as their exact bits, length-prefixed strings and
//! sequences, and bulk `f64` slices for the cofactor matrices.
//!
//! Each type that a snapshot holds implements [`Encode`] and [`Decode`] in
//! one place: the engine types in a `codec` child module of their own module
//! (`src/core/solution/codec.rs`, `src/core/blocked/codec.rs`, `src/core/params/codec.rs`,
//! `src/network/codec.rs`), which may read their private fields. Those
//! impls destructure the type exhaustively, so a field added to it fails to
//! compile until the codec writes it (and [`crate::service::snapshot::FORMAT_VERSION`]
//! is raised). This module depends on nothing else in the crate.
//!
//! Decoding never panics and never allocates more than the input can hold: a
//! length is checked against the bytes left before anything is reserved.

use faer::Mat;
use std::collections::HashMap;
use std::sync::Arc;
use thiserror::Error;

/// Why bytes do not decode.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CodecError {
    /// The input ended inside a value.
    #[error("truncated: {wanted} more bytes wanted at offset {at}, {left} left")]
    Truncated {
        /// Offset of the value.
        at: usize,
        /// Bytes the value needs.
        wanted: usize,
        /// Bytes left.
        left: usize,
    },
    /// A value that the writer never writes (a bad tag, bad UTF-8, an
    /// inconsistent index).
    #[error("invalid {what} at offset {at}")]
    Invalid {
        /// What was being read.
        what: &'static str,
        /// Offset after it.
        at: usize,
    },
}

/// Result of a decoding step.
pub type DecodeResult<T> = Result<T, CodecError>;

/// A growing byte buffer values are written into.
#[derive(Debug, Default)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    /// An empty writer into `buf`'s memory (its contents dropped), with room
    /// for `bytes`: a writer that encodes one large value after another
    /// reuses its pages instead of having new ones mapped and zeroed.
    pub fn reusing(mut buf: Vec<u8>, bytes: usize) -> Self {
        buf.clear();
        buf.reserve(bytes);
        Self { buf }
    }

    /// The bytes written so far.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    /// Number of bytes written so far.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Whether nothing was written yet.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Raw bytes, no length.
    pub fn raw(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// One byte.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A `u32`, little-endian.
    pub fn u32(&mut self, v: u32) {
        self.raw(&v.to_le_bytes());
    }

    /// A `u64`, little-endian.
    pub fn u64(&mut self, v: u64) {
        self.raw(&v.to_le_bytes());
    }

    /// An `i64`, little-endian.
    pub fn i64(&mut self, v: i64) {
        self.raw(&v.to_le_bytes());
    }

    /// A `usize` as a `u64`.
    pub fn usize(&mut self, v: usize) {
        self.u64(v as u64);
    }

    /// An `f64` as its exact bits.
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }

    /// A length-prefixed run of `f64`, in bulk.
    pub fn f64s(&mut self, v: &[f64]) {
        self.usize(v.len());
        self.bits(v);
    }

    /// The bits of `v`, little-endian, without a length: grown once and
    /// filled in place, which the compiler turns into a plain copy on a
    /// little-endian machine (a push per value was a tenth of a snapshot's
    /// encoding at 100,000 parameters).
    fn bits(&mut self, v: &[f64]) {
        let at = self.buf.len();
        self.buf.resize(at + 8 * v.len(), 0);
        for (out, x) in self.buf[at..].chunks_exact_mut(8).zip(v) {
            out.copy_from_slice(&x.to_bits().to_le_bytes());
        }
    }

    /// A length-prefixed UTF-8 string.
    pub fn str(&mut self, s: &str) {
        self.usize(s.len());
        self.raw(s.as_bytes());
    }

    /// Any encodable value.
    pub fn put<T: Encode + ?Sized>(&mut self, v: &T) {
        v.encode(self);
    }

    /// The lower triangle of a square matrix (the only part the engines keep
    /// current), column by column, and the capacity it had reserved.
    pub fn lower_triangle(&mut self, q: &Mat<f64>, capacity: usize) {
        let n = q.nrows();
        self.usize(n);
        self.usize(capacity);
        self.buf.reserve(8 * n * (n + 1) / 2);
        for j in 0..n {
            self.bits(&q.col_as_slice(j)[j..n]);
        }
    }
}

/// A cursor over bytes being decoded.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader at the start of `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// An [`CodecError::Invalid`] at the current offset.
    pub fn invalid(&self, what: &'static str) -> CodecError {
        CodecError::Invalid { what, at: self.pos }
    }

    /// The next `n` raw bytes.
    pub fn raw(&mut self, n: usize) -> DecodeResult<&'a [u8]> {
        if n > self.remaining() {
            return Err(CodecError::Truncated {
                at: self.pos,
                wanted: n,
                left: self.remaining(),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> DecodeResult<[u8; N]> {
        let mut a = [0; N];
        a.copy_from_slice(self.raw(N)?);
        Ok(a)
    }

    /// One byte.
    pub fn u8(&mut self) -> DecodeResult<u8> {
        Ok(self.raw(1)?[0])
    }

    /// A `u32`.
    pub fn u32(&mut self) -> DecodeResult<u32> {
        self.array().map(u32::from_le_bytes)
    }

    /// A `u64`.
    pub fn u64(&mut self) -> DecodeResult<u64> {
        self.array().map(u64::from_le_bytes)
    }

    /// An `i64`.
    pub fn i64(&mut self) -> DecodeResult<i64> {
        self.array().map(i64::from_le_bytes)
    }

    /// A `usize` written as a `u64`.
    pub fn usize(&mut self) -> DecodeResult<usize> {
        let v = self.u64()?;
        usize::try_from(v).map_err(|_| self.invalid("size"))
    }

    /// A count of items of at least `min_bytes` each: never more than the
    /// bytes left can hold, so that garbage cannot reserve gigabytes.
    pub fn len(&mut self, min_bytes: usize) -> DecodeResult<usize> {
        let n = self.usize()?;
        if n.saturating_mul(min_bytes.max(1)) > self.remaining() {
            return Err(CodecError::Truncated {
                at: self.pos,
                wanted: n.saturating_mul(min_bytes.max(1)),
                left: self.remaining(),
            });
        }
        Ok(n)
    }

    /// An `f64` from its bits.
    pub fn f64(&mut self) -> DecodeResult<f64> {
        self.u64().map(f64::from_bits)
    }

    /// A length-prefixed run of `f64`.
    pub fn f64s(&mut self) -> DecodeResult<Vec<f64>> {
        let n = self.len(8)?;
        Ok(self
            .raw(8 * n)?
            .chunks_exact(8)
            .map(|c| f64::from_bits(u64::from_le_bytes(c.try_into().expect("8 bytes"))))
            .collect())
    }

    /// A length-prefixed UTF-8 string.
    pub fn str(&mut self) -> DecodeResult<&'a str> {
        let n = self.len(1)?;
        let bytes = self.raw(n)?;
        std::str::from_utf8(bytes).map_err(|_| self.invalid("UTF-8 string"))
    }

    /// Any decodable value.
    pub fn get<T: Decode>(&mut self) -> DecodeResult<T> {
        T::decode(self)
    }

    /// A matrix written by [`Writer::lower_triangle`]: its lower triangle,
    /// zeros above, with the capacity reserved that it had.
    pub fn lower_triangle(&mut self) -> DecodeResult<(Mat<f64>, usize)> {
        let n = self.usize()?;
        let capacity = self.usize()?;
        let count = n
            .checked_mul(n + 1)
            .map(|c| c / 2)
            .ok_or_else(|| self.invalid("matrix size"))?;
        if capacity < n || count.saturating_mul(8) > self.remaining() {
            return Err(self.invalid("matrix size"));
        }
        let bytes = self.raw(8 * count)?;
        let mut q = Mat::<f64>::zeros(0, 0);
        q.reserve(capacity, capacity);
        q.resize_with(n, n, |_, _| 0.0);
        let mut values = bytes
            .chunks_exact(8)
            .map(|c| f64::from_bits(u64::from_le_bytes(c.try_into().expect("8 bytes"))));
        for j in 0..n {
            let col = q
                .col_mut(j)
                .subrows_mut(j, n - j)
                .try_as_col_major_mut()
                .expect("a matrix column is contiguous")
                .as_slice_mut();
            for (e, v) in col.iter_mut().zip(&mut values) {
                *e = v;
            }
        }
        Ok((q, capacity))
    }

    /// Fails unless every byte was read.
    pub fn finish(&self) -> DecodeResult<()> {
        if self.remaining() == 0 {
            Ok(())
        } else {
            Err(self.invalid("trailing bytes"))
        }
    }
}

/// A value that a snapshot can hold.
pub trait Encode {
    /// Appends the value to `w`.
    fn encode(&self, w: &mut Writer);
}

/// A value that a snapshot can give back, bit for bit.
pub trait Decode: Sized {
    /// Reads the value from `r`.
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self>;
}

macro_rules! primitive {
    ($($t:ty => $m:ident),*) => {$(
        impl Encode for $t {
            fn encode(&self, w: &mut Writer) {
                w.$m(*self);
            }
        }
        impl Decode for $t {
            fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
                r.$m()
            }
        }
    )*};
}

primitive!(u8 => u8, u32 => u32, u64 => u64, i64 => i64, usize => usize, f64 => f64);

impl Encode for bool {
    fn encode(&self, w: &mut Writer) {
        w.u8(u8::from(*self));
    }
}

impl Decode for bool {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(r.invalid("bool")),
        }
    }
}

impl Encode for str {
    fn encode(&self, w: &mut Writer) {
        w.str(self);
    }
}

impl Encode for String {
    fn encode(&self, w: &mut Writer) {
        w.str(self);
    }
}

impl Decode for String {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        r.str().map(str::to_owned)
    }
}

impl<T: Encode> Encode for Option<T> {
    fn encode(&self, w: &mut Writer) {
        match self {
            None => w.u8(0),
            Some(v) => {
                w.u8(1);
                v.encode(w);
            }
        }
    }
}

impl<T: Decode> Decode for Option<T> {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(None),
            1 => T::decode(r).map(Some),
            _ => Err(r.invalid("option tag")),
        }
    }
}

impl<T: Encode> Encode for [T] {
    fn encode(&self, w: &mut Writer) {
        w.usize(self.len());
        for v in self {
            v.encode(w);
        }
    }
}

impl<T: Encode> Encode for Vec<T> {
    fn encode(&self, w: &mut Writer) {
        self.as_slice().encode(w);
    }
}

impl<T: Decode> Decode for Vec<T> {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let n = r.len(1)?;
        (0..n).map(|_| T::decode(r)).collect()
    }
}

impl<T: Encode, const N: usize> Encode for [T; N] {
    fn encode(&self, w: &mut Writer) {
        for v in self {
            v.encode(w);
        }
    }
}

impl<T: Decode + Copy + Default, const N: usize> Decode for [T; N] {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut a = [T::default(); N];
        for e in &mut a {
            *e = T::decode(r)?;
        }
        Ok(a)
    }
}

impl<A: Encode, B: Encode> Encode for (A, B) {
    fn encode(&self, w: &mut Writer) {
        self.0.encode(w);
        self.1.encode(w);
    }
}

impl<A: Decode, B: Decode> Decode for (A, B) {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok((A::decode(r)?, B::decode(r)?))
    }
}

impl<T: Encode + ?Sized> Encode for Arc<T> {
    fn encode(&self, w: &mut Writer) {
        (**self).encode(w);
    }
}

impl<T: Decode> Decode for Arc<T> {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        T::decode(r).map(Arc::new)
    }
}

impl<T: Encode + ?Sized> Encode for Box<T> {
    fn encode(&self, w: &mut Writer) {
        (**self).encode(w);
    }
}

impl<T: Decode> Decode for Box<T> {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        T::decode(r).map(Box::new)
    }
}

/// Writes a map's entries sorted by key, so that equal maps give equal bytes.
pub fn encode_map<K: Encode + Ord, V: Encode, S: std::hash::BuildHasher>(
    w: &mut Writer,
    map: &HashMap<K, V, S>,
) {
    let mut entries: Vec<(&K, &V)> = map.iter().collect();
    entries.sort_unstable_by(|a, b| a.0.cmp(b.0));
    w.usize(entries.len());
    for (k, v) in entries {
        k.encode(w);
        v.encode(w);
    }
}

/// Reads a map written by [`encode_map`].
pub fn decode_map<
    K: Decode + Eq + std::hash::Hash,
    V: Decode,
    S: std::hash::BuildHasher + Default,
>(
    r: &mut Reader<'_>,
) -> DecodeResult<HashMap<K, V, S>> {
    let n = r.len(2)?;
    let mut map = HashMap::with_capacity_and_hasher(n, S::default());
    for _ in 0..n {
        let k = K::decode(r)?;
        let v = V::decode(r)?;
        if map.insert(k, v).is_some() {
            return Err(r.invalid("duplicate map key"));
        }
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip_bit_for_bit() {
        let mut w = Writer::default();
        let odd = [0.1 + 0.2, -0.0, f64::MIN_POSITIVE / 3.0, f64::NAN, 1e300];
        w.f64s(&odd);
        w.put(&Some("station/X0400".to_string()));
        w.put(&vec![(3usize, [1.5f64, -2.5])]);
        let mut q = Mat::<f64>::zeros(3, 3);
        for i in 0..3 {
            for j in 0..=i {
                q[(i, j)] = (i * 10 + j) as f64 / 7.0;
            }
        }
        w.lower_triangle(&q, 8);
        let bytes = w.into_bytes();
        let mut r = Reader::new(&bytes);
        let back = r.f64s().unwrap();
        assert!(
            odd.iter()
                .zip(&back)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        assert_eq!(r.get::<Option<String>>().unwrap().unwrap(), "station/X0400");
        assert_eq!(
            r.get::<Vec<(usize, [f64; 2])>>().unwrap(),
            vec![(3, [1.5, -2.5])]
        );
        let (q2, cap) = r.lower_triangle().unwrap();
        assert_eq!(cap, 8);
        for i in 0..3 {
            for j in 0..=i {
                assert_eq!(q[(i, j)].to_bits(), q2[(i, j)].to_bits());
            }
        }
        r.finish().unwrap();
    }

    #[test]
    fn garbage_lengths_fail_without_allocating() {
        let mut w = Writer::default();
        w.u64(u64::MAX / 2);
        let bytes = w.into_bytes();
        assert!(Reader::new(&bytes).f64s().is_err());
        assert!(Reader::new(&bytes).get::<Vec<String>>().is_err());
        assert!(Reader::new(&bytes).lower_triangle().is_err());
        assert!(Reader::new(&bytes[..3]).u64().is_err());
    }
}
