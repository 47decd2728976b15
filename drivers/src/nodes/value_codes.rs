//! The codes of a value-table enum in the loaded DBC: looked up by label at start-up, so a DBC
//! that numbers a table differently from wipcar.dbc still decodes to the right variant.

use wipcar_dbc::MessageCodec;
use wipcar_dbc::vocab::ValueTable;

use crate::Error;

/// Physical codes of an enum's variants, read from the signal's value table at start-up.
#[derive(Debug, Clone)]
pub(crate) struct ValueCodes<E: ValueTable> {
    /// `codes[i]` is the code of `E::ALL[i]`.
    codes: Vec<f64>,
    _enum: std::marker::PhantomData<E>,
}

impl<E: ValueTable> ValueCodes<E> {
    /// The codes of every variant of `E` in the value table of signal `index` of `codec`; an
    /// error names the first label the table lacks.
    pub(crate) fn new(codec: &MessageCodec, index: usize) -> Result<Self, Error> {
        let sig = codec.signal(index).ok_or_else(|| Error::Mapping {
            message: codec.name().to_string(),
            reason: format!("no signal index {index}"),
        })?;
        let mut codes = Vec::with_capacity(E::ALL.len());
        for &v in E::ALL {
            let code = sig.value_of(v.label()).ok_or_else(|| Error::Mapping {
                message: codec.name().to_string(),
                reason: format!(
                    "signal {} has no value-table entry {:?}",
                    sig.name(),
                    v.label()
                ),
            })?;
            codes.push(code);
        }
        Ok(ValueCodes {
            codes,
            _enum: std::marker::PhantomData,
        })
    }

    /// The variant of a decoded physical value (`None` outside the table).
    pub(crate) fn decode(&self, phys: f64) -> Option<E> {
        self.codes
            .iter()
            .position(|&c| c == phys)
            .map(|i| E::ALL[i])
    }

    /// The physical value to encode for `v`.
    pub(crate) fn encode(&self, v: E) -> f64 {
        let i = E::ALL.iter().position(|&x| x == v).unwrap_or(0);
        self.codes[i]
    }
}
