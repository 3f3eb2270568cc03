"""The Celery application and its tasks (thin: ids in, a service function does the work)."""
