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


def test_docs_pages_load_their_assets_from_the_service(client):
    """No CDN (tests/api/test_web_docs.py renders them in Chromium)."""
    docs, redoc = client.get("/docs"), client.get("/redoc")
    assert "swagger" in docs.text.lower() and "redoc" in redoc.text.lower()
    if docs.status_code == 200:  # the web assets are built (make web)
        assert "/static/swagger-ui/swagger-ui-bundle.js" in docs.text
        assert "/static/redoc/redoc.standalone.js" in redoc.text
    for page in (docs, redoc):
        assert page.status_code in (200, 503)
        assert "cdn." not in page.text and "fonts.googleapis" not in page.text


def test_request_schemas_forbid_extra_fields(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for name in ("ObjectCreate", "MeshIn", "BoxSpec", "SphereSpec", "CylinderSpec", "CapsuleSpec"):
        assert schemas[name]["additionalProperties"] is False, name
    vertex = schemas["MeshIn"]["properties"]["vertices"]
    assert vertex["maxItems"] > 0 and vertex["items"]["minItems"] == 3
    assert vertex["items"]["maxItems"] == 3
