"""The OpenAPI document: every request body has examples, every route its problems."""

from __future__ import annotations


def _resolve(doc: dict, schema: dict) -> dict:
    ref = schema.get("$ref")
    return doc["components"]["schemas"][ref.rsplit("/", 1)[1]] if ref else schema


def test_every_request_body_has_examples(client):
    doc = client.get("/openapi.json").json()
    bodies = 0
    for path, operations in doc["paths"].items():
        for method, operation in operations.items():
            for media, content in operation.get("requestBody", {}).get("content", {}).items():
                bodies += 1
                schema = _resolve(doc, content["schema"])
                if media == "application/json":
                    assert content.get("examples") or schema.get("examples"), (method, path)
                else:  # a form: every non-file field shows an example
                    for name, field in schema["properties"].items():
                        field = _resolve(doc, field)
                        if field.get("format") == "binary" or "contentMediaType" in field:
                            continue
                        assert (
                            "examples" in field
                            or "enum" in field
                            or any(
                                "examples" in alt or "enum" in alt for alt in field.get("anyOf", ())
                            )
                        ), (method, path, name)
    assert bodies >= 3


def test_docs_pages_are_served(client):
    assert "swagger" in client.get("/docs").text.lower()
    assert client.get("/redoc").status_code == 200


def test_request_schemas_forbid_extra_fields(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for name in ("ObjectCreate", "MeshIn", "BoxSpec", "SphereSpec", "CylinderSpec", "CapsuleSpec"):
        assert schemas[name]["additionalProperties"] is False, name
    vertex = schemas["MeshIn"]["properties"]["vertices"]
    assert vertex["maxItems"] > 0 and vertex["items"]["minItems"] == 3
    assert vertex["items"]["maxItems"] == 3
