"""User tools: trajectory publisher, bag recorder, report, demo, validation, process launcher, CLI."""
