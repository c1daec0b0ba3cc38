//! A per-node value as configuration writes it: one number for every node, or an array of
//! `N`, node 1 first. Scenario files and the control API take the same form ([`PerNode`]).

use std::fmt;

use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

use crate::error::ConfigError;

/// One value for every node, or one per node (`N` values, node 1 first).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(untagged)]
pub enum PerNode {
    All(f64),
    Each(Vec<f64>),
}

impl PerNode {
    /// The `n` values; a wrong-length array is refused.
    pub fn expand(&self, what: &str, n: usize) -> Result<Vec<f64>, ConfigError> {
        match self {
            Self::All(x) => Ok(vec![*x; n]),
            Self::Each(v) if v.len() == n => Ok(v.clone()),
            Self::Each(v) => Err(ConfigError::WrongLength {
                what: what.to_string(),
                expected: n,
                got: v.len(),
            }),
        }
    }

    /// [`expand`](Self::expand), every value positive and finite (the error names the node
    /// of an array's bad value).
    pub fn expand_positive(&self, what: &str, n: usize) -> Result<Vec<f64>, ConfigError> {
        let v = self.expand(what, n)?;
        for (k, x) in v.iter().enumerate() {
            if !(x.is_finite() && *x > 0.0) {
                let what = if matches!(self, Self::All(_)) {
                    what.to_string()
                } else {
                    format!("{what} of node {}", k + 1)
                };
                return Err(ConfigError::out_of_range(what, "positive and finite", x));
            }
        }
        Ok(v)
    }
}

/// By hand rather than `untagged`: serde's untagged error ("did not match any variant") does
/// not say what was expected.
impl<'de> Deserialize<'de> for PerNode {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct PerNodeVisitor;
        impl<'de> Visitor<'de> for PerNodeVisitor {
            type Value = PerNode;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number (for every node) or an array of numbers (one per node)")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<PerNode, E> {
                Ok(PerNode::All(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<PerNode, E> {
                Ok(PerNode::All(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<PerNode, E> {
                Ok(PerNode::All(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<PerNode, A::Error> {
                let mut values = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
                while let Some(v) = seq.next_element::<f64>()? {
                    values.push(v);
                }
                Ok(PerNode::Each(values))
            }
        }
        deserializer.deserialize_any(PerNodeVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::PerNode;

    #[derive(serde::Deserialize)]
    struct File {
        mu: PerNode,
    }

    #[test]
    fn a_number_or_an_array_in_toml_and_json() {
        let f: File = toml::from_str("mu = 2").unwrap();
        assert_eq!(f.mu, PerNode::All(2.0));
        let f: File = toml::from_str("mu = [0.1, 0.2]").unwrap();
        assert_eq!(f.mu.expand("mu", 2).unwrap(), vec![0.1, 0.2]);
        assert!(f.mu.expand("mu", 3).is_err());
        let err = toml::from_str::<File>("mu = \"fast\"")
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("a number (for every node) or an array"),
            "{err}"
        );
        let e = PerNode::Each(vec![0.1, -1.0]).expand_positive("mu", 2);
        assert!(e.unwrap_err().to_string().contains("mu of node 2"));
    }
}
