"""What the web service's domains share: settings, database, dependencies, errors, runtime."""
