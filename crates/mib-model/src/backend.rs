//! Run-time choice of the burn CPU backend. burn 0.22 keeps the backend in the tensor's
//! [`Device`], so every network in this crate is written once against `Tensor<D>` and runs on
//! whichever device it was loaded onto.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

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

impl Backend {
    /// Every backend, in a stable order (for tests and benchmarks that run all of them).
    pub const ALL: [Backend; 2] = [Backend::Flex, Backend::Ndarray];

    /// The burn device of this backend.
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            // burn 0.22 deprecates ndarray in favour of flex; mib keeps it selectable on purpose.
            #[allow(deprecated)]
            Backend::Ndarray => Device::ndarray(),
        }
    }

    /// The lowercase name used on command lines (`flex`, `ndarray`).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::Ndarray => "ndarray",
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "flex" => Ok(Backend::Flex),
            "ndarray" => Ok(Backend::Ndarray),
            other => Err(format!(
                "unknown backend {other:?} (expected \"flex\" or \"ndarray\")"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for b in Backend::ALL {
            assert_eq!(b.name().parse::<Backend>(), Ok(b));
        }
        assert!("cuda".parse::<Backend>().is_err());
    }
}
