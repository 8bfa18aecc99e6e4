//! JSON output that refuses non-finite numbers: `serde_json` silently writes NaN and ±∞
//! as `null`, which a reader cannot tell from "absent". [`to_string_pretty`] first walks
//! the value with a serializer that only looks at numbers, and names the first field
//! that is not finite.

use serde::Serialize;
use serde::ser;

/// Pretty JSON of `value`, or the dotted path of the first non-finite number in it.
pub fn to_string_pretty<T: Serialize + ?Sized>(value: &T) -> Result<String, String> {
    let mut check = FiniteCheck { path: Vec::new() };
    value.serialize(&mut check).map_err(|e| e.0)?;
    serde_json::to_string_pretty(value).map_err(|e| e.to_string())
}

#[derive(Debug)]
struct NonFinite(String);

impl std::fmt::Display for NonFinite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for NonFinite {}
impl ser::Error for NonFinite {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        NonFinite(msg.to_string())
    }
}

struct FiniteCheck {
    path: Vec<String>,
}

impl FiniteCheck {
    fn number(&self, x: f64) -> Result<(), NonFinite> {
        if x.is_finite() {
            Ok(())
        } else {
            let at = if self.path.is_empty() {
                "(top level)".to_string()
            } else {
                self.path.join(".")
            };
            Err(NonFinite(format!(
                "field `{at}` is {x}, which JSON cannot represent (it would be written as null)"
            )))
        }
    }
    fn nested<T: Serialize + ?Sized>(&mut self, key: String, v: &T) -> Result<(), NonFinite> {
        self.path.push(key);
        let r = v.serialize(&mut *self);
        self.path.pop();
        r
    }
}

type Ok_ = Result<(), NonFinite>;

impl<'a> ser::Serializer for &'a mut FiniteCheck {
    type Ok = ();
    type Error = NonFinite;
    type SerializeSeq = Seq<'a>;
    type SerializeTuple = Seq<'a>;
    type SerializeTupleStruct = Seq<'a>;
    type SerializeTupleVariant = Seq<'a>;
    type SerializeMap = Seq<'a>;
    type SerializeStruct = Seq<'a>;
    type SerializeStructVariant = Seq<'a>;

    fn serialize_f64(self, v: f64) -> Ok_ {
        self.number(v)
    }
    fn serialize_f32(self, v: f32) -> Ok_ {
        self.number(v as f64)
    }
    fn serialize_bool(self, _: bool) -> Ok_ {
        Ok(())
    }
    fn serialize_i64(self, _: i64) -> Ok_ {
        Ok(())
    }
    fn serialize_u64(self, _: u64) -> Ok_ {
        Ok(())
    }
    fn serialize_str(self, _: &str) -> Ok_ {
        Ok(())
    }
    fn serialize_bytes(self, _: &[u8]) -> Ok_ {
        Ok(())
    }
    fn serialize_char(self, _: char) -> Ok_ {
        Ok(())
    }
    fn serialize_i8(self, _: i8) -> Ok_ {
        Ok(())
    }
    fn serialize_i16(self, _: i16) -> Ok_ {
        Ok(())
    }
    fn serialize_i32(self, _: i32) -> Ok_ {
        Ok(())
    }
    fn serialize_u8(self, _: u8) -> Ok_ {
        Ok(())
    }
    fn serialize_u16(self, _: u16) -> Ok_ {
        Ok(())
    }
    fn serialize_u32(self, _: u32) -> Ok_ {
        Ok(())
    }
    fn serialize_none(self) -> Ok_ {
        Ok(())
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Ok_ {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Ok_ {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Ok_ {
        Ok(())
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Ok_ {
        Ok(())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _: &'static str, v: &T) -> Ok_ {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> Ok_ {
        self.nested(variant.to_string(), v)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
    fn serialize_tuple(self, _: usize) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Seq<'a>, NonFinite> {
        Ok(Seq::new(self))
    }
}

/// Elements, fields and map entries: each is checked under its index, name or key.
struct Seq<'a> {
    check: &'a mut FiniteCheck,
    index: usize,
    key: Option<String>,
}

impl<'a> Seq<'a> {
    fn new(check: &'a mut FiniteCheck) -> Self {
        Seq {
            check,
            index: 0,
            key: None,
        }
    }
    fn element<T: Serialize + ?Sized>(&mut self, v: &T) -> Ok_ {
        let key = self.index.to_string();
        self.index += 1;
        self.check.nested(key, v)
    }
}

impl ser::SerializeSeq for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Ok_ {
        self.element(v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}
impl ser::SerializeTuple for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Ok_ {
        self.element(v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}
impl ser::SerializeTupleStruct for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Ok_ {
        self.element(v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}
impl ser::SerializeTupleVariant for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Ok_ {
        self.element(v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}
impl ser::SerializeMap for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, k: &T) -> Ok_ {
        // keys are names; render them for the path
        self.key = Some(
            serde_json::to_value(k)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_else(|| self.index.to_string()),
        );
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Ok_ {
        let key = self.key.take().unwrap_or_else(|| self.index.to_string());
        self.index += 1;
        self.check.nested(key, v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}
impl ser::SerializeStruct for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, v: &T) -> Ok_ {
        self.check.nested(key.to_string(), v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}
impl ser::SerializeStructVariant for Seq<'_> {
    type Ok = ();
    type Error = NonFinite;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, v: &T) -> Ok_ {
        self.check.nested(key.to_string(), v)
    }
    fn end(self) -> Ok_ {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Inner {
        rate: f64,
        list: Vec<f64>,
    }
    #[derive(Serialize)]
    struct Outer {
        name: &'static str,
        inner: Option<Inner>,
    }

    #[test]
    fn finite_values_serialize_like_serde_json() {
        let v = Outer {
            name: "a",
            inner: Some(Inner {
                rate: 0.5,
                list: vec![1.0, 2.0],
            }),
        };
        assert_eq!(
            to_string_pretty(&v).unwrap(),
            serde_json::to_string_pretty(&v).unwrap()
        );
    }

    #[test]
    fn a_non_finite_number_is_refused_with_its_path() {
        let v = Outer {
            name: "a",
            inner: Some(Inner {
                rate: 0.5,
                list: vec![1.0, f64::NAN],
            }),
        };
        let e = to_string_pretty(&v).unwrap_err();
        assert!(e.contains("`inner.list.1`") && e.contains("NaN"), "{e}");
        let v = Outer {
            name: "a",
            inner: Some(Inner {
                rate: f64::NEG_INFINITY,
                list: vec![],
            }),
        };
        assert!(to_string_pretty(&v).unwrap_err().contains("inner.rate"));
    }
}
