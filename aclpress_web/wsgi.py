"""WSGI entry point (gunicorn aclpress_web.wsgi)."""

import os

from django.core.wsgi import get_wsgi_application

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "aclpress_web.settings")
application = get_wsgi_application()

# A web process killed mid-upload leaves its scratch folder: the next one to start removes it.
from sessions.scratch import clean_scratch  # noqa: E402 (needs the app registry loaded above)

clean_scratch()
