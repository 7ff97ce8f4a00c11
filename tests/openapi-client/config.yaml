# openapi-python-client's configuration for the client tests/it/openapi_client.rs generates.
# The generator reads request bodies of JSON, forms and application/octet-stream only; an agent's
# telemetry is JSON lines (application/x-ndjson, `format: binary` in the document), sent as the
# bytes they are, with their own Content-Type.
content_type_overrides:
  application/x-ndjson: application/octet-stream
