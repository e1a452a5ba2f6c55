"""Rigid-body ice (DESIGN.md section 3, stage 7): bodies, contacts, integration."""
