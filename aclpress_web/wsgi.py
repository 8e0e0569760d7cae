"""WSGI entry point (gunicorn aclpress_web.wsgi)."""

import os

from django.core.wsgi import get_wsgi_application

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "aclpress_web.settings")
application = get_wsgi_application()
