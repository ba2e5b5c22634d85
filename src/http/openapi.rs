//! The OpenAPI document's jobs and what it says beyond what the derives give. [`Jobs`] writes
//! every job of the registry from its declaration ([`Job`]): its path, its request body (JSON
//! with its example, or protobuf), its answers (JSON, protobuf, and SVG where it draws) and the
//! problems every job may answer, its schemas, its exclusive fields. [`Refine`] adds the
//! headers every answer carries, 405 answers, and each property's description where utoipa
//! puts it on the inner schema of an optional field.

use utoipa::openapi::header::HeaderBuilder;
use utoipa::openapi::path::{HttpMethod, OperationBuilder};
use utoipa::openapi::request_body::RequestBodyBuilder;
use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, Schema, SchemaFormat, Type};
use utoipa::openapi::{
    ContentBuilder, OpenApi, Ref, RefOr, Required, ResponseBuilder, ResponsesBuilder,
};
use utoipa::{PartialSchema, ToSchema};

use crate::jobs::{Job, StreamJob};
use crate::registry::{self, Visit};
use crate::wire::{FromProto, StreamProto, ToProto};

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

/// The target list as GeoJSON (`Accept: application/geo+json`): a FeatureCollection.
pub struct GeoJson;

impl utoipa::PartialSchema for GeoJson {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(Type::Object)
            .description(Some(
                "A GeoJSON FeatureCollection (RFC 7946): each target a Feature whose geometry is \
                 a Point [longitude, latitude] on WGS 84 and whose properties are the target's \
                 fields as the JSON answer gives them (the request's crs not local).",
            ))
            .into()
    }
}

impl utoipa::ToSchema for GeoJson {}

/// The problems every job may answer, by status.
const PROBLEMS: [(&str, &str); 5] = [
    ("400", "Malformed body"),
    ("413", "Body over the limit"),
    ("415", "Unsupported Content-Type"),
    ("422", "Invalid field"),
    ("503", "At capacity or timed out; see Retry-After"),
];

/// Every job of the registry in the document (see the module's doc).
pub struct Jobs;

impl utoipa::Modify for Jobs {
    fn modify(&self, doc: &mut OpenApi) {
        struct Add<'a>(&'a mut OpenApi);
        impl Visit for Add<'_> {
            fn job<J>(&mut self)
            where
                J: Job,
                J::Request: FromProto,
                J::Answer: ToProto,
            {
                add_job::<J>(self.0);
            }
            fn stream<S: StreamJob + StreamProto>(&mut self) {}
        }
        registry::visit(&mut Add(doc));
    }
}

/// A body of schema `T`: a reference to it.
fn reference<T: ToSchema>() -> RefOr<Schema> {
    RefOr::Ref(Ref::from_schema_name(T::name()))
}

/// Job `J`'s path and schemas.
fn add_job<J: Job>(doc: &mut OpenApi) {
    let mut json = ContentBuilder::new().schema(Some(reference::<J::Request>()));
    if let Some((name, body)) = J::EXAMPLE
        && let Ok(value) = serde_json::from_str::<serde_json::Value>(body)
    {
        json = json.examples_from_iter([(
            name,
            utoipa::openapi::example::ExampleBuilder::new()
                .summary(format!("examples/{}", J::NAME))
                .value(Some(value))
                .build(),
        )]);
    }
    let body = RequestBodyBuilder::new()
        .content("application/json", json.build())
        .content(
            "application/x-protobuf",
            ContentBuilder::new()
                .schema(Some(reference::<Protobuf>()))
                .build(),
        )
        .required(Some(Required::True))
        .build();
    let mut ok = ResponseBuilder::new()
        .description(J::ANSWER)
        .content(
            "application/json",
            ContentBuilder::new()
                .schema(Some(reference::<J::Answer>()))
                .build(),
        )
        .content(
            "application/x-protobuf",
            ContentBuilder::new()
                .schema(Some(reference::<Protobuf>()))
                .build(),
        );
    for media in J::RENDERS {
        let schema = match *media {
            crate::jobs::picture::GEOJSON => reference::<GeoJson>(),
            _ => reference::<Svg>(),
        };
        ok = ok.content(*media, ContentBuilder::new().schema(Some(schema)).build());
    }
    let mut responses = ResponsesBuilder::new().response("200", ok.build());
    let others: Vec<&str> = crate::jobs::picture::RENDERINGS
        .into_iter()
        .filter(|m| !J::RENDERS.contains(m))
        .collect();
    let not_drawn = format!(
        "Accept asks for {}, which {} does not answer",
        others.join(" or "),
        J::NAME
    );
    let drawn = (!others.is_empty()).then_some(("406", not_drawn.as_str()));
    for (code, description) in PROBLEMS.iter().copied().chain(drawn) {
        responses = responses.response(code, problem(description));
    }
    let operation = OperationBuilder::new()
        .tag("jobs")
        .summary(Some(J::SUMMARY))
        .operation_id(Some(J::NAME))
        .request_body(Some(body))
        .responses(responses.build())
        .build();
    doc.paths.add_path_operation(
        format!("/v1/{}", J::NAME),
        vec![HttpMethod::Post],
        operation,
    );
    let components = doc.components.get_or_insert_with(Default::default);
    let mut schemas = vec![
        (J::Request::name().into_owned(), J::Request::schema()),
        (J::Answer::name().into_owned(), J::Answer::schema()),
        (Protobuf::name().into_owned(), Protobuf::schema()),
        (Svg::name().into_owned(), Svg::schema()),
        (GeoJson::name().into_owned(), GeoJson::schema()),
    ];
    J::Request::schemas(&mut schemas);
    J::Answer::schemas(&mut schemas);
    for (name, schema) in schemas {
        components.schemas.entry(name).or_insert(schema);
    }
    if let Some(one_of) = J::exclusive_fields()
        && let Some(RefOr::T(Schema::Object(object))) =
            components.schemas.get_mut(J::Request::name().as_ref())
    {
        object
            .extensions
            .get_or_insert_with(Default::default)
            .insert("oneOf".into(), one_of);
    }
}

/// A problem answer of a job (RFC 9457).
fn problem(description: &str) -> utoipa::openapi::Response {
    ResponseBuilder::new()
        .description(description)
        .content(
            "application/problem+json",
            ContentBuilder::new()
                .schema(Some(RefOr::Ref(Ref::from_schema_name("Problem"))))
                .build(),
        )
        .build()
}

/// The document's additions (see the module's doc).
pub struct Refine;

impl utoipa::Modify for Refine {
    fn modify(&self, doc: &mut OpenApi) {
        lift_descriptions(doc);
        closed_variants(doc, "BackgroundSpec");
        closed_variants(doc, "LagSpec");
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
