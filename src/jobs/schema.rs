//! OpenAPI schemas of the vector shapes: `[x, y, z]` as an array of exactly three numbers,
//! four readings as exactly four of those, a 3×3 matrix as three rows. Fields name them with
//! `#[schema(value_type = schema::Vec3)]` (a `$ref` beside which the field's doc comment stays
//! its description); the unit and frame are the field's.
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{
    ArrayBuilder, ArrayItems, KnownFormat, ObjectBuilder, Schema, SchemaFormat, Type,
};

/// A schema-only type: the OpenAPI component `$name`, built by `$build`.
macro_rules! shape {
    ($name:ident, $build:ident, $doc:literal) => {
        #[doc = $doc]
        pub struct $name;
        impl utoipa::PartialSchema for $name {
            fn schema() -> RefOr<Schema> {
                let mut s = $build();
                if let Schema::Array(a) = &mut s {
                    a.description = Some($doc.into());
                }
                s.into()
            }
        }
        impl utoipa::ToSchema for $name {}
    };
}

shape!(
    Vec3,
    vec3,
    "A vector [x, y, z]; its unit and frame are those of the field that holds it."
);
shape!(
    Sigma3,
    sigma3,
    "Three standard deviations [x, y, z], each ≥ 0; their unit and frame are those of the field \
     that holds them."
);
shape!(
    Vec3x4,
    vec3x4,
    "One [x, y, z] per sensor, in the order s1, s2, s3, s4."
);
shape!(
    Mat3,
    mat3,
    "A 3×3 matrix as three rows [[xx, xy, xz], [yx, yy, yz], [zx, zy, zz]]."
);
shape!(
    Mat3x4,
    mat3x4,
    "One 3×3 matrix (three rows) per sensor, in the order s1, s2, s3, s4."
);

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

/// `[x, y, z]`.
pub fn vec3() -> Schema {
    array_of(number(), 3)
}

/// `[x, y, z]`, each ≥ 0.
pub fn sigma3() -> Schema {
    let at_least_zero = ObjectBuilder::new()
        .schema_type(Type::Number)
        .format(Some(SchemaFormat::KnownFormat(KnownFormat::Double)))
        .minimum(Some(0.0))
        .into();
    array_of(at_least_zero, 3)
}

/// Four `[x, y, z]`, s1..s4.
pub fn vec3x4() -> Schema {
    array_of(vec3(), 4)
}

/// A 3×3 matrix as three rows.
pub fn mat3() -> Schema {
    array_of(vec3(), 3)
}

/// Four 3×3 matrices, s1..s4.
pub fn mat3x4() -> Schema {
    array_of(mat3(), 4)
}

/// A survey line's id: an integer, or a string of at most 31 bytes.
pub struct LineIdSchema;

impl utoipa::PartialSchema for LineIdSchema {
    fn schema() -> RefOr<Schema> {
        use utoipa::openapi::schema::OneOfBuilder;
        OneOfBuilder::new()
            .item(
                ObjectBuilder::new()
                    .schema_type(Type::Integer)
                    .minimum(Some(-9_007_199_254_740_991i64))
                    .maximum(Some(9_007_199_254_740_991i64)),
            )
            .item(
                ObjectBuilder::new()
                    .schema_type(Type::String)
                    .max_length(Some(31)),
            )
            .description(Some(
                "A survey line's id: an integer (|n| < 2^53, as a column of doubles holds it), or a \
                 string of at most 31 bytes of UTF-8.",
            ))
            .into()
    }
}

impl utoipa::ToSchema for LineIdSchema {}

/// The noise seed: an unsigned 64-bit integer, 0 to 2⁶⁴ − 1.
pub fn seed() -> Schema {
    ObjectBuilder::new()
        .schema_type(Type::Integer)
        .description(Some(
            "Seed of the ChaCha8 generator, 0 to 2⁶⁴ − 1: the same seed gives the same readings \
             on every machine. Default 0.",
        ))
        .minimum(Some(0usize))
        .maximum(Some(u64::MAX as usize))
        .into()
}
