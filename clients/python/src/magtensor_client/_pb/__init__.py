"""Generated from proto/magtensor/v1/magtensor.proto by generate_stubs.py: do not edit."""
