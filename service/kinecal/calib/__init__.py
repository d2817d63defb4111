"""Pure numerical core: robot models, error models, identifiers. No web, store or job imports."""
