"""The planner's sub-commands of the ``stringfold`` CLI (plug-ins registered in pyproject.toml)."""
