//! A key given twice in a JSON object. serde_json keeps the last one silently, so a file with a
//! tensor listed twice, or a setting given twice, would load as whichever came last.

use std::collections::HashSet;
use std::fmt;

use serde::de::{Deserialize, Deserializer, Error as _, MapAccess, SeqAccess, Visitor};

use crate::error::shown;

/// Any JSON value, walked only to check that no object in it gives a key twice.
struct Unique;

impl<'de> Deserialize<'de> for Unique {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(UniqueVisitor)
    }
}

struct UniqueVisitor;

impl<'de> Visitor<'de> for UniqueVisitor {
    type Value = Unique;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> std::result::Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_i64<E>(self, _: i64) -> std::result::Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_u64<E>(self, _: u64) -> std::result::Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_f64<E>(self, _: f64) -> std::result::Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_str<E>(self, _: &str) -> std::result::Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_unit<E>(self) -> std::result::Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Unique, A::Error> {
        while seq.next_element::<Unique>()?.is_some() {}
        Ok(Unique)
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<Unique, A::Error> {
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if seen.contains(&key) {
                return Err(A::Error::custom(format!(
                    "key '{}' is given twice",
                    shown(&key)
                )));
            }
            map.next_value::<Unique>()?;
            seen.insert(key);
        }
        Ok(Unique)
    }
}

/// The first key given twice in one object of `json` (valid JSON), with where it is.
pub fn duplicate_key(json: &str) -> Option<String> {
    serde_json::from_str::<Unique>(json)
        .err()
        .map(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_key_given_twice_at_any_depth() {
        assert_eq!(
            duplicate_key(r#"{"a": 1, "b": [1, {"c": 2}], "d": null}"#),
            None
        );
        let top = duplicate_key(r#"{"a": 1, "a": 2}"#).unwrap();
        assert!(top.starts_with("key 'a' is given twice at line 1"), "{top}");
        let deep = duplicate_key(r#"{"a": [{"x": 1}, {"y": true, "y": false}]}"#).unwrap();
        assert!(deep.starts_with("key 'y' is given twice"), "{deep}");
        // The same key in two objects is fine.
        assert_eq!(duplicate_key(r#"[{"k": 1}, {"k": 2}]"#), None);
    }
}
