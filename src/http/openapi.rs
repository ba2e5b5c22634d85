//! What the OpenAPI document says beyond what the derives give: the protobuf body's schema, the
//! examples in `examples/`, the headers every answer carries, 405 answers, and each property's
//! description where utoipa puts it on the inner schema of an optional field.

use utoipa::openapi::header::HeaderBuilder;
use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, Schema, SchemaFormat, Type};
use utoipa::openapi::{OpenApi, RefOr, ResponseBuilder};

/// A `magtensor.v1` protobuf message (`proto/magtensor/v1/magtensor.proto`): the request type
/// named by the path (`SimulateRequest`, `LocalizeRequest`, `CalibrateRequest`), or its answer.
pub struct Protobuf;

impl utoipa::PartialSchema for Protobuf {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(Type::String)
            .format(Some(SchemaFormat::KnownFormat(KnownFormat::Binary)))
            .description(Some(
                "A magtensor.v1 protobuf message (proto/magtensor/v1/magtensor.proto): the \
                 operation's request or response message, e.g. LocalizeRequest.",
            ))
            .into()
    }
}

impl utoipa::ToSchema for Protobuf {}

/// A picture of the answer (`Accept: image/svg+xml`): an SVG document.
pub struct Svg;

impl utoipa::PartialSchema for Svg {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(Type::String)
            .description(Some(
                "An SVG document picturing the answer: for simulate, the errors along the \
                 survey with their predictions and the estimates in plan view; for calibrate, \
                 each rotation's residual against its heading before and after the fit.",
            ))
            .into()
    }
}

impl utoipa::ToSchema for Svg {}

/// The request examples: the bodies in `examples/`, which a test runs.
const EXAMPLES: [(&str, &str, &str); 3] = [
    (
        "/v1/simulate",
        "paper_line",
        include_str!("../../examples/simulate.json"),
    ),
    (
        "/v1/localize",
        "one_sample_nonlinear",
        include_str!("../../examples/localize.json"),
    ),
    (
        "/v1/calibrate",
        "twelve_headings_known_source",
        include_str!("../../examples/calibrate.json"),
    ),
];

/// The document's additions (see the module's doc).
pub struct Refine;

impl utoipa::Modify for Refine {
    fn modify(&self, doc: &mut OpenApi) {
        lift_descriptions(doc);
        exclusive_fields(doc);
        closed_variants(doc, "BackgroundSpec");
        for (path, name, body) in EXAMPLES {
            let Ok(value) = serde_json::from_str::<serde_json::Value>(body) else {
                continue;
            };
            let content = doc
                .paths
                .paths
                .get_mut(path)
                .and_then(|item| item.post.as_mut())
                .and_then(|op| op.request_body.as_mut())
                .and_then(|b| match b {
                    RefOr::T(b) => b.content.get_mut("application/json"),
                    RefOr::Ref(_) => None,
                });
            if let Some(RefOr::T(content)) = content {
                content.examples.insert(
                    name.to_string(),
                    RefOr::T(
                        utoipa::openapi::example::ExampleBuilder::new()
                            .summary(format!("examples/{}", path.trim_start_matches("/v1/")))
                            .value(Some(value))
                            .build(),
                    ),
                );
            }
        }
        let request_id = || {
            HeaderBuilder::new()
                .schema(Some(ObjectBuilder::new().schema_type(Type::String)))
                .description(Some(
                    "The request's own x-request-id, or one made for it; every log line of the \
                     request carries it.",
                ))
                .build()
        };
        for item in doc.paths.paths.values_mut() {
            let post = item.post.is_some();
            for op in [item.get.as_mut(), item.post.as_mut()]
                .into_iter()
                .flatten()
            {
                for (code, response) in op.responses.responses.iter_mut() {
                    let RefOr::T(response) = response else {
                        continue;
                    };
                    response
                        .headers
                        .insert("x-request-id".into(), request_id().into());
                    if code == "503" && post {
                        response.headers.insert(
                            "Retry-After".into(),
                            HeaderBuilder::new()
                                .schema(Some(ObjectBuilder::new().schema_type(Type::Integer)))
                                .description(Some(
                                    "Seconds to wait before retrying (1) when every job slot \
                                     was taken.",
                                ))
                                .build()
                                .into(),
                        );
                    }
                }
                op.responses.responses.insert(
                    "405".into(),
                    RefOr::T(problem_response("The path exists but not with this method")),
                );
            }
        }
    }
}

/// A response whose body is an RFC 9457 problem.
fn problem_response(description: &str) -> utoipa::openapi::Response {
    ResponseBuilder::new()
        .description(description)
        .content(
            "application/problem+json",
            utoipa::openapi::ContentBuilder::new()
                .schema(Some(RefOr::Ref(utoipa::openapi::Ref::from_schema_name(
                    "Problem",
                ))))
                .build(),
        )
        .header(
            "x-request-id",
            HeaderBuilder::new()
                .schema(Some(ObjectBuilder::new().schema_type(Type::String)))
                .description(Some("The request's id."))
                .build(),
        )
        .build()
}

/// Fields that exclude each other, as `oneOf` on their object, exactly as the jobs judge them
/// (an absent field and `null` are the same; `samples: []` beside `sample_columns` is allowed):
/// a simulation has `line` or `stations`; a localize or targets job `samples` (at least one)
/// or `sample_columns`.
fn exclusive_fields(doc: &mut OpenApi) {
    use serde_json::json;
    let rules = [
        (
            "SimulateRequest",
            json!([
                {"required": ["line"],
                 "properties": {"line": {"type": "object"}, "stations": {"type": "null"}}},
                {"required": ["stations"],
                 "properties": {"stations": {"type": "array"}, "line": {"type": "null"}}}
            ]),
        ),
        (
            "TargetsRequest",
            json!([
                {"required": ["sample_columns"],
                 "properties": {"sample_columns": {"type": "object"}, "samples": {"maxItems": 0}}},
                {"required": ["samples"],
                 "properties": {"samples": {"minItems": 1}, "sample_columns": {"type": "null"}}}
            ]),
        ),
        (
            "LocalizeRequest",
            json!([
                {"required": ["sample_columns"],
                 "properties": {"sample_columns": {"type": "object"}, "samples": {"maxItems": 0}}},
                {"required": ["samples"],
                 "properties": {"samples": {"minItems": 1}, "sample_columns": {"type": "null"}}}
            ]),
        ),
    ];
    let Some(components) = doc.components.as_mut() else {
        return;
    };
    for (name, one_of) in rules {
        if let Some(RefOr::T(Schema::Object(object))) = components.schemas.get_mut(name) {
            object
                .extensions
                .get_or_insert_with(Default::default)
                .insert("oneOf".into(), one_of);
        }
    }
}

/// utoipa leaves the variants of a tagged enum open; the job refuses a field of another mode
/// (`{"mode": "none", "field_nt": …}`), so each variant says it takes only its own fields.
fn closed_variants(doc: &mut OpenApi, name: &str) {
    use utoipa::openapi::schema::AdditionalProperties;
    let Some(components) = doc.components.as_mut() else {
        return;
    };
    if let Some(RefOr::T(Schema::OneOf(one_of))) = components.schemas.get_mut(name) {
        for item in &mut one_of.items {
            if let RefOr::T(Schema::Object(object)) = item {
                object.additional_properties =
                    Some(Box::new(AdditionalProperties::FreeForm(false)));
            }
        }
    }
}

/// utoipa writes an optional field as `oneOf: [<schema>, null]` and puts the field's doc comment
/// on the first alternative; move it to the property, where readers and generators look.
fn lift_descriptions(doc: &mut OpenApi) {
    let Some(components) = doc.components.as_mut() else {
        return;
    };
    // A schema with a flattened part (`allOf`) has its own properties in its object items.
    let objects = components
        .schemas
        .values_mut()
        .flat_map(|schema| match schema {
            RefOr::T(Schema::Object(object)) => vec![object],
            RefOr::T(Schema::AllOf(all_of)) => all_of
                .items
                .iter_mut()
                .filter_map(|item| match item {
                    RefOr::T(Schema::Object(object)) => Some(object),
                    _ => None,
                })
                .collect(),
            _ => vec![],
        });
    for object in objects {
        for property in object.properties.values_mut() {
            let RefOr::T(Schema::OneOf(one_of)) = property else {
                continue;
            };
            if one_of.description.is_some() {
                continue;
            }
            for item in one_of.items.iter_mut() {
                let found = match item {
                    RefOr::Ref(r) if !r.description.is_empty() => {
                        Some(std::mem::take(&mut r.description))
                    }
                    RefOr::T(Schema::Object(o)) => o.description.take(),
                    RefOr::T(Schema::Array(a)) => a.description.take(),
                    _ => None,
                };
                if let Some(d) = found {
                    one_of.description = Some(d);
                    break;
                }
            }
        }
    }
}
