"""The Celery app: configuration from Django settings (``CELERY_*``), tasks from the apps."""

import os

from celery import Celery

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "aclpress_web.settings")

app = Celery("aclpress")
app.config_from_object("django.conf:settings", namespace="CELERY")
app.autodiscover_tasks()
