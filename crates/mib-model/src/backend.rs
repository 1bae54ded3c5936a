//! Run-time choice of the burn CPU backend. burn 0.22 keeps the backend in the tensor's
//! [`Device`], so every network in this crate is written once against `Tensor<D>` and runs on
//! whichever device it was loaded onto.

use burn::tensor::Device;

use crate::error::Error;

/// The burn CPU backends mib is built with.
///
/// Both give the same results within the golden tolerances (1e-4 on a forward pass); `Flex` is
/// several times faster on this workload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum Backend {
    /// burn-flex, the pure-Rust CPU backend (default).
    #[default]
    Flex,
    /// burn-ndarray, the backend the original design names (deprecated upstream in burn 0.22).
    Ndarray,
}

mib_core::named_enum! {
    Backend, "backend", Error, |message| Error::Config { what: "backend", message };
    Flex => "flex",
    Ndarray => "ndarray",
}

impl Backend {
    /// The burn device of this backend.
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            // burn 0.22 deprecates ndarray in favour of flex; mib keeps it selectable on purpose.
            #[allow(deprecated)]
            Backend::Ndarray => Device::ndarray(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for b in Backend::ALL {
            assert_eq!(b.name().parse::<Backend>().expect("parses"), b);
            assert_eq!(
                b.name()
                    .to_uppercase()
                    .parse::<Backend>()
                    .expect("any case"),
                b
            );
        }
        let e = "cuda".parse::<Backend>().expect_err("unknown");
        assert!(
            e.to_string()
                .contains("unknown backend \"cuda\" (expected flex or ndarray)"),
            "{e}"
        );
    }
}
