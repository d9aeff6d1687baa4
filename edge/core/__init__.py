"""Pure core: config, errors, types. Standard library and numpy only."""
