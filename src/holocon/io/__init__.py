"""Reading systems: YAML files and text (load, the whitelist expression parser), the cache, atomic files."""
