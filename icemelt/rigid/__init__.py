"""Rigid-body ice: bodies, contacts, integration (the rigid stage of docs/architecture.md,
"The step"; docs/model.md)."""
