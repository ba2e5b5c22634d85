//! OpenAPI schemas of the vector shapes: `[x, y, z]` as an array of exactly three numbers,
//! four readings as exactly four of those, a 3×3 matrix as three rows.
use utoipa::openapi::schema::{
    ArrayBuilder, ArrayItems, KnownFormat, ObjectBuilder, OneOfBuilder, Schema, SchemaFormat,
    SchemaType, Type,
};

fn number() -> Schema {
    ObjectBuilder::new()
        .schema_type(Type::Number)
        .format(Some(SchemaFormat::KnownFormat(KnownFormat::Double)))
        .into()
}

fn array_of(items: Schema, n: usize) -> Schema {
    ArrayBuilder::new()
        .items(ArrayItems::RefOrSchema(Box::new(items.into())))
        .min_items(Some(n))
        .max_items(Some(n))
        .into()
}

fn nullable(s: Schema) -> Schema {
    OneOfBuilder::new()
        .item(s)
        .item(ObjectBuilder::new().schema_type(SchemaType::Type(Type::Null)))
        .into()
}

/// `[x, y, z]`.
pub fn vec3() -> Schema {
    array_of(number(), 3)
}

/// `[x, y, z]` or null.
pub fn vec3_nullable() -> Schema {
    nullable(vec3())
}

/// Four `[x, y, z]`, s1..s4.
pub fn vec3x4() -> Schema {
    array_of(vec3(), 4)
}

/// Four `[x, y, z]` or null.
pub fn vec3x4_nullable() -> Schema {
    nullable(vec3x4())
}

/// A 3×3 matrix as three rows.
pub fn mat3() -> Schema {
    array_of(vec3(), 3)
}

/// An unsigned 64-bit integer, 0 to 2⁶⁴ − 1 (a noise seed).
pub fn uint64() -> Schema {
    ObjectBuilder::new()
        .schema_type(Type::Integer)
        .minimum(Some(0usize))
        .maximum(Some(u64::MAX as usize))
        .into()
}

/// A flat column of numbers in which an absent value is `null`.
pub fn nullable_numbers() -> Schema {
    ArrayBuilder::new()
        .items(ArrayItems::RefOrSchema(Box::new(nullable(number()).into())))
        .into()
}
