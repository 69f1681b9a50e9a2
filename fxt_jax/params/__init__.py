"""Parameter sets: the ParamSet pytree, its JSON schema and files, the presets."""
