//! The compiled description of one signal: its DBC attributes, and the raw <-> physical
//! conversions and bit insertion that encoding uses.

use std::sync::Arc;

use super::bit_layout::{BitLayout, RawKind};
use super::{ByteOrder, Multiplex, ValueKind};
use crate::error::EncodeError;

/// The compiled description of one signal. Read-only; obtained from
/// [`MessageCodec::signals`](super::MessageCodec::signals) or
/// [`MessageCodec::signal`](super::MessageCodec::signal).
#[derive(Debug, Clone)]
pub struct SignalCodec {
    pub(crate) name: Arc<str>,
    pub(crate) start_bit: u16,
    pub(crate) len: u8,
    pub(crate) byte_order: ByteOrder,
    pub(crate) kind: ValueKind,
    pub(crate) factor: f64,
    pub(crate) offset: f64,
    pub(crate) min: Option<f64>,
    pub(crate) max: Option<f64>,
    pub(crate) unit: String,
    pub(crate) multiplex: Multiplex,
    pub(crate) values: Vec<(i64, String)>,
    pub(crate) comment: Option<String>,
    pub(crate) receivers: Vec<String>,
    /// Shift of the least significant bit in the 64-bit word of this signal's byte order.
    pub(crate) shift: u8,
    /// `len` ones.
    pub(crate) mask: u64,
    /// `1 / factor`, for [`raw_integer`].
    pub(crate) inv_factor: f64,
    /// The encoder's fast path (integer signals): the physical values it takes straight to
    /// their raw integer, `[min - tol, max + tol]` of the DBC range as [`Self::to_raw`] checks
    /// it (infinite where the DBC gives no bound), and the raw integers the bits carry.
    pub(crate) fast: FastRange,
}

/// See [`SignalCodec::fast`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct FastRange {
    lo_phys: f64,
    hi_phys: f64,
    lo_raw: f64,
    end_raw: f64,
}

impl FastRange {
    /// No fast path: every comparison with NaN fails, so every value takes the full path.
    pub(crate) const NONE: FastRange = FastRange {
        lo_phys: f64::NAN,
        hi_phys: f64::NAN,
        lo_raw: f64::NAN,
        end_raw: f64::NAN,
    };

    /// The fast path of `s`, from the same range and raw bounds [`SignalCodec::to_raw`]'s full
    /// path checks; none for float signals.
    pub(crate) fn of(s: &SignalCodec) -> Self {
        match s.kind {
            ValueKind::Float32 | ValueKind::Float64 => FastRange::NONE,
            ValueKind::Unsigned | ValueKind::Signed => {
                let (lo_phys, hi_phys) = s.accepted_range();
                let (lo_raw, end_raw) = s.raw_bounds();
                FastRange {
                    lo_phys,
                    hi_phys,
                    lo_raw,
                    end_raw,
                }
            }
        }
    }
}

/// 2^n exactly, for n <= 64, built from its bits (the encoder's hot path: a u128 to f64
/// conversion is a library call).
fn pow2(n: u8) -> f64 {
    f64::from_bits((1023 + u64::from(n)) << 52)
}

/// `x.round_ties_even()` without the library call (`rint`) that the x86-64 baseline makes of
/// it (`roundsd` needs SSE4.1): below 2^52 in magnitude, adding and subtracting 2^52 rounds to an
/// integer with the FPU's default round-to-nearest-even, which Rust never changes; at or above
/// 2^52 (and for NaN and infinities) `x` is already integral or not a number and is returned
/// as it is. The sign is put back so that -0.3 gives -0.0, as `rint` does.
#[inline]
pub(crate) fn round_ties_even(x: f64) -> f64 {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    let a = x.abs();
    if a < TWO_52 {
        ((a + TWO_52) - TWO_52).copysign(x)
    } else {
        x
    }
}

/// `round_ties_even(x / factor)` (`x` the physical value less the offset, `inv` = `1 / factor`),
/// the raw integer of a physical value, bit for bit as that division gives it, mostly without
/// the division (15-20 cycles of latency on the encoder's path; the multiplication is 4). The
/// product `q = x * inv` and the quotient are both within 1e-15 of the exact quotient,
/// relatively, so they round to the same integer unless they lie within 1e-12 (relatively) of a
/// half-integer; there the division decides, as it does for the non-finite and for every |q|
/// above about 5e11 (where that margin exceeds 0.5).
pub(crate) fn raw_integer(x: f64, factor: f64, inv: f64) -> f64 {
    let q = x * inv;
    let r = round_ties_even(q);
    if (q - r).abs() < 0.5 - 1e-12 * q.abs().max(1.0) {
        r
    } else {
        round_ties_even(x / factor)
    }
}

impl SignalCodec {
    /// The signal's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The DBC start bit (LSB for Intel, MSB in sawtooth numbering for Motorola).
    pub fn start_bit(&self) -> u16 {
        self.start_bit
    }
    /// Length in bits (1..=64).
    pub fn bit_len(&self) -> u8 {
        self.len
    }
    /// Byte order.
    pub fn byte_order(&self) -> ByteOrder {
        self.byte_order
    }
    /// Raw value interpretation.
    pub fn kind(&self) -> ValueKind {
        self.kind
    }
    /// Scale factor: physical = raw * factor + offset.
    pub fn factor(&self) -> f64 {
        self.factor
    }
    /// Offset: physical = raw * factor + offset.
    pub fn offset(&self) -> f64 {
        self.offset
    }
    /// DBC minimum, `None` when the DBC range is `[0|0]` (no limit, as in cantools).
    pub fn minimum(&self) -> Option<f64> {
        self.min
    }
    /// DBC maximum, `None` when the DBC range is `[0|0]` (no limit, as in cantools).
    pub fn maximum(&self) -> Option<f64> {
        self.max
    }
    /// Unit string (may be empty).
    pub fn unit(&self) -> &str {
        &self.unit
    }
    /// Multiplexing role.
    pub fn multiplex(&self) -> Multiplex {
        self.multiplex
    }
    /// Value table (`VAL_`): raw value and its name, in DBC order.
    pub fn value_table(&self) -> &[(i64, String)] {
        &self.values
    }
    /// The name of a raw value in the value table.
    pub fn value_name(&self, raw: i64) -> Option<&str> {
        self.values
            .iter()
            .find(|(v, _)| *v == raw)
            .map(|(_, n)| n.as_str())
    }
    /// The physical value of a value-table entry by name (e.g. `"ARMED"` -> 2.0), to look up
    /// once at start-up and compare decoded values against.
    pub fn value_of(&self, name: &str) -> Option<f64> {
        self.values
            .iter()
            .find(|(_, n)| n == name)
            .map(|(v, _)| *v as f64 * self.factor + self.offset)
    }
    /// The DBC comment (`CM_ SG_`).
    pub fn comment(&self) -> Option<&str> {
        self.comment.as_deref()
    }
    /// Receiving nodes.
    pub fn receivers(&self) -> &[String] {
        &self.receivers
    }

    /// The smallest and largest physical values the signal's bits can carry (before the DBC
    /// range is applied). For float signals this is the float type's finite range.
    pub fn representable_range(&self) -> (f64, f64) {
        let (lo, hi) = match self.kind {
            ValueKind::Unsigned => (0.0, self.mask as f64),
            ValueKind::Signed => {
                let half = pow2(self.len - 1);
                (-half, half - 1.0)
            }
            ValueKind::Float32 => (f64::from(f32::MIN), f64::from(f32::MAX)),
            ValueKind::Float64 => (f64::MIN, f64::MAX),
        };
        let a = lo * self.factor + self.offset;
        let b = hi * self.factor + self.offset;
        if a <= b { (a, b) } else { (b, a) }
    }

    /// Integer raw values the bits carry: `lo <= raw < end` (both exact powers of two).
    fn raw_bounds(&self) -> (f64, f64) {
        match self.kind {
            ValueKind::Signed => {
                let half = pow2(self.len - 1);
                (-half, half)
            }
            _ => (0.0, pow2(self.len)),
        }
    }

    /// The encodable physical value nearest to 0.
    pub(crate) fn nearest_to_zero(&self) -> f64 {
        let lo = self.min.unwrap_or(f64::NEG_INFINITY);
        let hi = self.max.unwrap_or(f64::INFINITY);
        match self.kind {
            ValueKind::Float32 | ValueKind::Float64 => 0.0f64.clamp(lo, hi),
            ValueKind::Unsigned | ValueKind::Signed => {
                // Raw interval allowed by the bits and the DBC range (with cantools' tolerance).
                let (mut rlo, end) = self.raw_bounds();
                // The largest integer below `end` that f64 holds (end - 1 unless 64 bits).
                let mut rhi = (end - 1.0).min(end.next_down());
                let tol = 1e-6;
                let a = (lo - self.offset) / self.factor;
                let b = (hi - self.offset) / self.factor;
                let (a, b) = if a <= b { (a, b) } else { (b, a) };
                rlo = rlo.max((a - tol).ceil());
                rhi = rhi.min((b + tol).floor());
                if rlo > rhi {
                    // The DBC range and the bits have nothing in common: nothing encodes;
                    // give the DBC's bound so that `encode` names the problem.
                    return if lo.is_finite() { lo } else { self.offset };
                }
                let raw = (-self.offset / self.factor)
                    .round_ties_even()
                    .max(rlo)
                    .min(rhi);
                raw * self.factor + self.offset
            }
        }
    }

    /// The packed layout the decode loop uses.
    pub(crate) fn layout(&self) -> BitLayout {
        BitLayout {
            mask: self.mask,
            factor: self.factor,
            offset: self.offset,
            shift: self.shift,
            len: self.len,
            order: self.byte_order,
            kind: match self.kind {
                ValueKind::Unsigned if self.len < 64 => RawKind::Unsigned63,
                ValueKind::Unsigned => RawKind::Unsigned64,
                ValueKind::Signed => RawKind::Signed,
                ValueKind::Float32 => RawKind::Float32,
                ValueKind::Float64 => RawKind::Float64,
            },
            mux: self.multiplex,
        }
    }

    /// Extracts the raw bits from the two words of [`super::words`].
    #[inline]
    pub(crate) fn extract(&self, le: u64, be: u64) -> u64 {
        self.layout().extract(le, be)
    }

    /// Writes raw bits into the frame bytes.
    #[inline]
    pub(crate) fn insert(&self, data: &mut [u8; 8], raw: u64) {
        let m = self.mask << self.shift;
        let v = (raw & self.mask) << self.shift;
        match self.byte_order {
            ByteOrder::Intel => {
                let w = u64::from_le_bytes(*data);
                *data = ((w & !m) | v).to_le_bytes();
            }
            ByteOrder::Motorola => {
                let w = u64::from_be_bytes(*data);
                *data = ((w & !m) | v).to_be_bytes();
            }
        }
    }

    /// One past the signal's last bit in network numbering (bit 0 = the first byte's most
    /// significant bit) for Motorola, in Intel numbering for Intel: the frame must have at
    /// least this many bits.
    pub(crate) fn network_end(&self) -> u64 {
        let start = u64::from(self.start_bit);
        let len = u64::from(self.len);
        match self.byte_order {
            ByteOrder::Intel => start + len,
            ByteOrder::Motorola => (start / 8) * 8 + 7 - (start % 8) + len,
        }
    }

    /// The bits this signal occupies in a frame of up to 64 bytes (bit `8 * byte + k` is bit
    /// k, LSB = 0, of that byte), whatever its byte order; bits past 512 are dropped.
    pub(crate) fn frame_bits(&self) -> [u64; 8] {
        let mut set = [0u64; 8];
        let start = u64::from(self.start_bit);
        for k in 0..u64::from(self.len) {
            let abs = match self.byte_order {
                ByteOrder::Intel => start + k,
                ByteOrder::Motorola => {
                    let net = (start / 8) * 8 + 7 - (start % 8) + k;
                    (net / 8) * 8 + 7 - net % 8
                }
            };
            if let Some(w) = set.get_mut((abs / 64) as usize) {
                *w |= 1 << (abs % 64);
            }
        }
        set
    }

    /// Bits this signal occupies, as a mask over the little-endian word (bit i = byte i/8,
    /// bit i%8), whatever its byte order.
    pub(crate) fn le_bit_mask(&self) -> u64 {
        let m = self.mask << self.shift;
        match self.byte_order {
            ByteOrder::Intel => m,
            ByteOrder::Motorola => m.swap_bytes(),
        }
    }

    /// Raw bits -> physical value.
    #[inline]
    pub(crate) fn to_physical(&self, raw: u64) -> f64 {
        self.layout().physical(raw)
    }

    /// The integer raw value as i64 (for value tables and multiplexor values).
    #[inline]
    pub(crate) fn raw_as_i64(&self, raw: u64) -> i64 {
        self.layout().raw_as_i64(raw)
    }

    /// Physical value -> raw bits, with the DBC range and the bit-width checks.
    #[inline]
    pub(crate) fn to_raw(&self, message: &Arc<str>, value: f64) -> Result<u64, EncodeError> {
        // The hot path: an integer signal's value inside its DBC range whose raw integer the
        // bits carry. The result is the one the full path below gives such a value (the same
        // range test, the same rounding); anything else (NaN, out of range, a value-table
        // entry outside the range, floats) takes the full path and its errors.
        let f = &self.fast;
        if value >= f.lo_phys && value <= f.hi_phys {
            let r = raw_integer(value - self.offset, self.factor, self.inv_factor);
            if r >= f.lo_raw && r < f.end_raw {
                return Ok(match self.kind {
                    ValueKind::Signed => (r as i64) as u64 & self.mask,
                    _ => r as u64,
                });
            }
        }
        self.to_raw_full(message, value)
    }

    /// [`Self::to_raw`] for every value: the checks, the value table, the errors.
    #[inline(never)]
    fn to_raw_full(&self, message: &Arc<str>, value: f64) -> Result<u64, EncodeError> {
        if !value.is_finite() {
            return Err(EncodeError::NotFinite {
                message: message.clone(),
                signal: self.name.clone(),
                value,
            });
        }
        let out_of_range = |min: f64, max: f64| EncodeError::OutOfRange {
            message: message.clone(),
            signal: self.name.clone(),
            value,
            min,
            max,
        };
        let raw = match self.kind {
            ValueKind::Unsigned | ValueKind::Signed => {
                let r = raw_integer(value - self.offset, self.factor, self.inv_factor);
                let (lo, end) = self.raw_bounds();
                let fits = r >= lo && r < end;
                let raw = match self.kind {
                    ValueKind::Signed => (r as i64) as u64 & self.mask,
                    _ => r as u64,
                };
                // A value-table entry is accepted even outside the DBC range (as cantools does);
                // the table is searched only for a value outside the range (the encoder's hot
                // path is a value inside it).
                if self.check_dbc_range(value, &out_of_range).is_err() {
                    let in_table =
                        fits && self.values.iter().any(|(v, _)| *v == self.raw_as_i64(raw));
                    if !in_table {
                        self.check_dbc_range(value, &out_of_range)?;
                    }
                }
                if !fits {
                    let (a, b) = self.representable_range();
                    return Err(out_of_range(a, b));
                }
                raw
            }
            ValueKind::Float32 => {
                let scaled = (value - self.offset) / self.factor;
                self.check_dbc_range(value, &out_of_range)?;
                if scaled.abs() > f64::from(f32::MAX) {
                    let (a, b) = self.representable_range();
                    return Err(out_of_range(a, b));
                }
                u64::from((scaled as f32).to_bits())
            }
            ValueKind::Float64 => {
                let scaled = (value - self.offset) / self.factor;
                self.check_dbc_range(value, &out_of_range)?;
                if !scaled.is_finite() {
                    let (a, b) = self.representable_range();
                    return Err(out_of_range(a, b));
                }
                scaled.to_bits()
            }
        };
        Ok(raw)
    }

    /// The DBC range check, with cantools' tolerance of one millionth of the factor.
    fn check_dbc_range(
        &self,
        value: f64,
        err: &impl Fn(f64, f64) -> EncodeError,
    ) -> Result<(), EncodeError> {
        let (lo, hi) = self.accepted_range();
        if value < lo || value > hi {
            let min = self.min.unwrap_or(f64::NEG_INFINITY);
            let max = self.max.unwrap_or(f64::INFINITY);
            return Err(err(min, max));
        }
        Ok(())
    }

    /// The physical values the DBC range accepts: `[min - tol, max + tol]` with cantools'
    /// tolerance of a millionth of the factor, infinite where the DBC gives no bound.
    fn accepted_range(&self) -> (f64, f64) {
        let tol = self.factor.abs() * 1e-6;
        (
            self.min.unwrap_or(f64::NEG_INFINITY) - tol,
            self.max.unwrap_or(f64::INFINITY) + tol,
        )
    }
}

#[cfg(test)]
mod round_tests {
    use super::{raw_integer, round_ties_even};
    use proptest::prelude::*;

    fn by_division(x: f64, factor: f64) -> f64 {
        round_ties_even(x / factor)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        /// Any value, any factor of a DBC (decimal and binary scales, both signs).
        #[test]
        fn raw_integer_equals_the_division(
            x in prop::num::f64::ANY,
            factor in prop_oneof![
                Just(0.1), Just(0.01), Just(0.001), Just(1e-4), Just(0.05), Just(0.0625),
                Just(1.0 / 3.0), Just(-0.01), Just(3.6), Just(1e-300), Just(1e300),
                prop::num::f64::NORMAL | prop::num::f64::POSITIVE | prop::num::f64::NEGATIVE,
            ],
        ) {
            let got = raw_integer(x, factor, 1.0 / factor);
            let want = by_division(x, factor);
            prop_assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "x {x:e} factor {factor:e}: {got:e} != {want:e}");
        }

        /// Values at and next to the half-integers of the raw scale, where the product and the
        /// quotient could round apart.
        #[test]
        fn raw_integer_equals_the_division_at_half_integers(
            n in -1_000_000_000i64..1_000_000_000,
            factor in prop_oneof![Just(0.1), Just(0.01), Just(0.001), Just(0.05), Just(1.0 / 3.0), Just(-0.01), Just(3.6), 1e-6f64..1e3],
            ulps in -4i64..=4,
        ) {
            let x0 = (n as f64 + 0.5) * factor;
            let x = f64::from_bits((x0.to_bits() as i64 + ulps) as u64);
            let got = raw_integer(x, factor, 1.0 / factor);
            let want = by_division(x, factor);
            prop_assert!(got.to_bits() == want.to_bits(), "x {x:e} factor {factor:e}: {got:e} != {want:e}");
        }
    }

    #[test]
    fn round_ties_even_equals_std_bit_for_bit() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            -4_503_599_627_370_495.5,
            9_007_199_254_740_993.0,
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
        ];
        // Every tie and its neighbours over a range, and a spread of magnitudes.
        for i in -2000..2000 {
            let t = f64::from(i) + 0.5;
            xs.extend([t, t.next_up(), t.next_down()]);
        }
        let mut v = 1e-310_f64;
        while v < 1e20 {
            xs.extend([v, -v, v * 1.37, -v * 0.73]);
            v *= 3.1;
        }
        for x in xs {
            assert_eq!(
                round_ties_even(x).to_bits(),
                x.round_ties_even().to_bits(),
                "{x:e}"
            );
        }
        assert!(round_ties_even(f64::NAN).is_nan());
    }
}

#[cfg(test)]
mod pow2_tests {
    #[test]
    fn pow2_is_exact_for_every_signal_width() {
        for n in 0..=64u8 {
            assert_eq!(super::pow2(n), (1u128 << n) as f64, "2^{n}");
        }
    }
}

#[cfg(test)]
mod fast_path_tests {
    use super::{FastRange, SignalCodec, pow2};
    use crate::codec::{ByteOrder, Multiplex, ValueKind};
    use proptest::prelude::*;
    use std::sync::Arc;

    fn signal(
        kind: ValueKind,
        len: u8,
        factor: f64,
        offset: f64,
        range: Option<(f64, f64)>,
        table: bool,
    ) -> SignalCodec {
        let (min, max) = match range {
            Some((a, b)) => (Some(a), Some(b)),
            None => (None, None),
        };
        let mut s = SignalCodec {
            name: Arc::from("S"),
            start_bit: 0,
            len,
            byte_order: ByteOrder::Intel,
            kind,
            factor,
            offset,
            min,
            max,
            unit: String::new(),
            multiplex: Multiplex::Plain,
            values: if table {
                vec![(0, "ZERO".into()), (3, "THREE".into())]
            } else {
                Vec::new()
            },
            comment: None,
            receivers: Vec::new(),
            shift: 0,
            mask: if len == 64 {
                u64::MAX
            } else {
                (1u64 << len) - 1
            },
            inv_factor: 1.0 / factor,
            fast: FastRange::NONE,
        };
        s.fast = FastRange::of(&s);
        s
    }

    /// The result as text: the raw value, or the error's message.
    fn outcome(r: Result<u64, crate::error::EncodeError>) -> String {
        match r {
            Ok(v) => format!("ok {v}"),
            Err(e) => format!("err {e}"),
        }
    }

    fn kinds() -> impl Strategy<Value = ValueKind> {
        prop_oneof![
            Just(ValueKind::Unsigned),
            Just(ValueKind::Signed),
            Just(ValueKind::Float32),
            Just(ValueKind::Float64)
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        /// The fast path gives what the full path gives, for any value of any signal: ranges
        /// given or not, both signs of factor, offsets, 1- to 64-bit, value tables; the values
        /// anywhere (NaN, infinities, -0.0), at and around the range's ends and the raw ends.
        #[test]
        fn to_raw_is_to_raw_full(
            kind in kinds(),
            len in 1u8..=64,
            factor in prop_oneof![Just(1.0), Just(0.01), Just(-0.5), Just(0.0015339807878856412), Just(2.0), 1e-6f64..1e3],
            offset in prop_oneof![Just(0.0), Just(-20.0), -1e3f64..1e3],
            range in prop_oneof![Just(None), (-1e4f64..1e4, 0f64..1e4).prop_map(|(a, w)| Some((a, a + w)))],
            table in any::<bool>(),
            pick in 0usize..6,
            any_value in prop::num::f64::ANY,
            ulps in -3i64..=3,
        ) {
            let len = match kind { ValueKind::Float32 => 32, ValueKind::Float64 => 64, _ => len };
            let s = signal(kind, len, factor, offset, range, table);
            let (lo, end) = match kind { ValueKind::Signed => (-pow2(len - 1), pow2(len - 1)), _ => (0.0, pow2(len)) };
            let base = match pick {
                0 => any_value,
                1 => range.map_or(any_value, |r| r.0 - factor.abs() * 1e-6),
                2 => range.map_or(any_value, |r| r.1 + factor.abs() * 1e-6),
                3 => lo * factor + offset,
                4 => (end - 1.0) * factor + offset,
                _ => 3.0 * factor + offset,
            };
            let v = if base.is_finite() && base != 0.0 { f64::from_bits((base.to_bits() as i64 + ulps) as u64) } else { base };
            let name: Arc<str> = Arc::from("M");
            prop_assert_eq!(outcome(s.to_raw(&name, v)), outcome(s.to_raw_full(&name, v)), "value {:e}", v);
        }
    }

    #[test]
    fn the_special_values_take_the_full_path_and_its_errors() {
        let s = signal(
            ValueKind::Signed,
            16,
            0.01,
            0.0,
            Some((-300.0, 300.0)),
            false,
        );
        let name: Arc<str> = Arc::from("M");
        for v in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            300.5,
            -0.0,
            0.0,
            299.999_999_9,
            -300.000_001,
        ] {
            assert_eq!(
                outcome(s.to_raw(&name, v)),
                outcome(s.to_raw_full(&name, v)),
                "{v}"
            );
        }
        assert!(outcome(s.to_raw(&name, f64::NAN)).starts_with("err"));
        assert_eq!(outcome(s.to_raw(&name, -0.0)), "ok 0");
        assert_eq!(
            outcome(s.to_raw(&name, -1.0)),
            format!("ok {}", (-100i64) as u64 & 0xffff)
        );
    }
}
