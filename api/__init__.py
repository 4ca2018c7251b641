"""The HTTP face of cgahand: FastAPI app, schemas, errors and stores."""
