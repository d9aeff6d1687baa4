"""Stdlib-only plumbing that both ``edge`` and ``firmware_interface`` use, so that each thing
is written once: ``files`` (whole-file writes that survive a power cut) and ``rate`` (the token
bucket). Imports nothing of the project (an import-linter contract says so). It lives in
``firmware_interface`` because that package may not import ``edge`` and the project's layout
has no other top-level package."""
