"""The one settings module: everything that varies between machines comes from the environment.

Variables (docs/deployment.md lists them with examples):

DEBUG, SECRET_KEY, ALLOWED_HOSTS, DATABASE_URL, CELERY_BROKER_URL, AWS_STORAGE_BUCKET_NAME (and the
usual AWS_* / AWS_S3_ENDPOINT_URL), ACLPRESS_VAR_DIR, ACLPRESS_MAX_UPLOAD_MB, ACLPRESS_MAX_TABLE_MB,
ACLPRESS_MAX_UNZIPPED_MB, ACLPRESS_MAX_REQUEST_MB,
ACLPRESS_TASK_TIME_LIMIT_S, ACLPRESS_HEARTBEAT_S, ACLPRESS_STALE_RUN_S, ACLPRESS_REDISPATCH_S,
ACLPRESS_MAX_ATTEMPTS, ACLPRESS_SWEEP_EVERY_S, ACLPRESS_SCRATCH_DIR, ACLPRESS_STATIC_ROOT,
ACLPRESS_TRUSTED_PROXIES, ACLPRESS_INPUTS_KEY_TTL_S.
"""

from __future__ import annotations

import secrets
from datetime import timedelta
from pathlib import Path

import dj_database_url
import plotly
from django.core.exceptions import ImproperlyConfigured

from .env import env_bool, env_int, env_list, env_str

BASE_DIR = Path(__file__).resolve().parent.parent
VAR_DIR = Path(env_str("ACLPRESS_VAR_DIR", str(BASE_DIR / "var")))
VAR_DIR.mkdir(parents=True, exist_ok=True)

DEBUG = env_bool("DEBUG", False)


def _secret_key() -> str:
    key = env_str("SECRET_KEY")
    if key:
        return key
    if not DEBUG:
        raise ImproperlyConfigured("SECRET_KEY must be set when DEBUG is off")
    # Local use only: one key generated once, so sessions survive restarts.
    path = VAR_DIR / "secret_key"
    if not path.exists():
        path.write_text(secrets.token_urlsafe(50))
        path.chmod(0o600)
    return path.read_text().strip()


SECRET_KEY = _secret_key()
ALLOWED_HOSTS = env_list("ALLOWED_HOSTS", ["127.0.0.1", "localhost"])
CSRF_TRUSTED_ORIGINS = env_list("CSRF_TRUSTED_ORIGINS", [])

INSTALLED_APPS = [
    "django.contrib.admin",
    "django.contrib.auth",
    "django.contrib.contenttypes",
    "django.contrib.sessions",
    "django.contrib.messages",
    "whitenoise.runserver_nostatic",
    "django.contrib.staticfiles",
    "rest_framework",
    "rest_framework.authtoken",
    "axes",
    "django_filters",
    "drf_spectacular",
    # Swagger UI and ReDoc from the app's own static files: /api/docs/ renders with no internet.
    "drf_spectacular_sidecar",
    "patients",
    "sessions.apps.RehabSessionsConfig",
]

MIDDLEWARE = [
    "django.middleware.security.SecurityMiddleware",
    # Pages carry their charts' JSON: compressed, a patient page is a sixth of its size (Django's
    # BREACH mitigation pads each response; CSRF tokens are masked per request).
    "django.middleware.gzip.GZipMiddleware",
    # Before anything reads the body (CSRF reads POST): an oversized request is refused unread.
    "aclpress_web.middleware.RequestSizeLimitMiddleware",
    "whitenoise.middleware.WhiteNoiseMiddleware",
    "django.contrib.sessions.middleware.SessionMiddleware",
    "django.middleware.common.CommonMiddleware",
    "django.middleware.csrf.CsrfViewMiddleware",
    "django.contrib.auth.middleware.AuthenticationMiddleware",
    "django.contrib.messages.middleware.MessageMiddleware",
    "django.middleware.clickjacking.XFrameOptionsMiddleware",
    # Last, as django-axes asks: it turns a locked-out login into its 429 page.
    "axes.middleware.AxesMiddleware",
]

ROOT_URLCONF = "aclpress_web.urls"
WSGI_APPLICATION = "aclpress_web.wsgi.application"
TEMPLATES = [
    {
        "BACKEND": "django.template.backends.django.DjangoTemplates",
        "DIRS": [BASE_DIR / "templates"],
        "APP_DIRS": True,
        "OPTIONS": {
            "context_processors": [
                "django.template.context_processors.request",
                "django.contrib.auth.context_processors.auth",
                "django.contrib.messages.context_processors.messages",
                "aclpress_web.context.static_versions",
            ]
        },
    }
]

_database_url = env_str("DATABASE_URL", f"sqlite:///{VAR_DIR / 'aclpress.sqlite3'}")
try:
    DATABASES = {"default": dj_database_url.parse(_database_url, conn_max_age=60)}
except ValueError as exc:
    raise ImproperlyConfigured(f"DATABASE_URL is not a database URL: {exc}") from exc
if DATABASES["default"]["ENGINE"] == "django.db.backends.sqlite3":
    # The worker and the web process share the file: wait for each other's writes.
    DATABASES["default"]["OPTIONS"] = {"timeout": 30}
DEFAULT_AUTO_FIELD = "django.db.models.BigAutoField"

AUTH_PASSWORD_VALIDATORS = [
    {"NAME": "django.contrib.auth.password_validation.UserAttributeSimilarityValidator"},
    {"NAME": "django.contrib.auth.password_validation.MinimumLengthValidator", "OPTIONS": {"min_length": 10}},
    {"NAME": "django.contrib.auth.password_validation.CommonPasswordValidator"},
    {"NAME": "django.contrib.auth.password_validation.NumericPasswordValidator"},
]
# Brute-force protection for the login page, the admin and the token endpoint (django-axes: every
# route that calls authenticate() with its request). After ACLPRESS_LOGIN_FAILURES wrong passwords
# from one address for one username, that pair is locked for ACLPRESS_LOGIN_COOLOFF_MIN minutes,
# the right password included. Per (username, address): a clinic behind one NAT address is not
# locked out by one person's typos, and nobody can lock a colleague out from elsewhere.
AUTHENTICATION_BACKENDS = ["axes.backends.AxesStandaloneBackend", "django.contrib.auth.backends.ModelBackend"]
AXES_FAILURE_LIMIT = env_int("ACLPRESS_LOGIN_FAILURES", 5, minimum=1)
AXES_COOLOFF_TIME = timedelta(minutes=env_int("ACLPRESS_LOGIN_COOLOFF_MIN", 15, minimum=1))
AXES_LOCKOUT_PARAMETERS = [["username", "ip_address"]]
AXES_RESET_ON_SUCCESS = True
# A lock lasts its window from the failure that set it: attempts during the lock (the right password
# included) are refused without being counted, so nobody can hold a lock by retrying.
AXES_RESET_COOL_OFF_ON_FAILURE_DURING_LOCKOUT = False
# How many proxies the deployment puts in front of the server (the TLS proxy: 1). The lock-out keys
# on the address the first of them saw (X-Forwarded-For, aclpress_web.client_address); with 0 the
# header is ignored, since a client could write any address into it.
ACLPRESS_TRUSTED_PROXIES = env_int("ACLPRESS_TRUSTED_PROXIES", 0, minimum=0)
# Seconds a process keeps a clinic's data key (sessions.progress.inputs_key) before reading it again:
# pages and summaries cached on it may be that much older than the database; 0 reads it every time.
ACLPRESS_INPUTS_KEY_TTL_S = env_int("ACLPRESS_INPUTS_KEY_TTL_S", 2, minimum=0)
AXES_CLIENT_IP_CALLABLE = "aclpress_web.client_address.client_address"
AXES_VERBOSE = False
# API tokens expire this many hours after they were issued (POST /api/v1/auth/token/ issues a new
# one; DELETE revokes it).
ACLPRESS_TOKEN_TTL_H = env_int("ACLPRESS_TOKEN_TTL_H", 24 * 7, minimum=1)

# HTTPS: on by default when DEBUG is off. Behind a TLS proxy that sets X-Forwarded-Proto (the only
# supported production layout): secure cookies, HSTS, and plain-HTTP requests redirected.
ACLPRESS_HTTPS = env_bool("ACLPRESS_HTTPS", not DEBUG)
if ACLPRESS_HTTPS:
    SESSION_COOKIE_SECURE = CSRF_COOKIE_SECURE = True
    SECURE_SSL_REDIRECT = True
    # The container's own healthcheck asks over plain HTTP from inside.
    SECURE_REDIRECT_EXEMPT = [r"^healthz$"]
    SECURE_PROXY_SSL_HEADER = ("HTTP_X_FORWARDED_PROTO", "https")
    SECURE_HSTS_SECONDS = env_int("SECURE_HSTS_SECONDS", 365 * 24 * 3600, minimum=0)
    SECURE_HSTS_INCLUDE_SUBDOMAINS = env_bool("SECURE_HSTS_INCLUDE_SUBDOMAINS", True)
    SECURE_HSTS_PRELOAD = env_bool("SECURE_HSTS_PRELOAD", True)

LANGUAGE_CODE = "en-gb"
TIME_ZONE = "UTC"
USE_TZ = True

STATIC_URL = "static/"
# plotly.js from the plotly package itself (no CDN), under its version (/static/plotly-7.2.0/plotly.min.js),
# so a browser keeps it for good (WHITENOISE_IMMUTABLE_FILE_TEST) and an upgrade is a new address.
PLOTLY_STATIC_DIR = f"plotly-{plotly.__version__}"
STATICFILES_DIRS = [(PLOTLY_STATIC_DIR, str(Path(plotly.__file__).parent / "package_data"))]


def _immutable(path: str, url: str) -> bool:
    return url.startswith(f"/{STATIC_URL}{PLOTLY_STATIC_DIR}/")


WHITENOISE_IMMUTABLE_FILE_TEST = _immutable
# Collected at build time in the container image, so its own folder there (ACLPRESS_STATIC_ROOT),
# apart from the run-time ACLPRESS_VAR_DIR; beside the rest of var/ otherwise.
STATIC_ROOT = Path(env_str("ACLPRESS_STATIC_ROOT", str(VAR_DIR / "static")))
STATIC_ROOT.mkdir(parents=True, exist_ok=True)
MEDIA_URL = "media/"
MEDIA_ROOT = Path(env_str("MEDIA_ROOT", str(VAR_DIR / "media")))

_bucket = env_str("AWS_STORAGE_BUCKET_NAME")
STORAGES = {
    "default": (
        {"BACKEND": "storages.backends.s3.S3Storage", "OPTIONS": {"bucket_name": _bucket, "file_overwrite": False}}
        if _bucket
        else {"BACKEND": "django.core.files.storage.FileSystemStorage"}
    ),
    "staticfiles": {"BACKEND": "whitenoise.storage.CompressedStaticFilesStorage"},
}
if _bucket:
    AWS_S3_ENDPOINT_URL = env_str("AWS_S3_ENDPOINT_URL")
    AWS_S3_REGION_NAME = env_str("AWS_S3_REGION_NAME")

# Uploads: a 2 GB video streams to a temporary file in chunks, never whole into memory.
FILE_UPLOAD_MAX_MEMORY_SIZE = 2 * 1024 * 1024
DATA_UPLOAD_MAX_MEMORY_SIZE = 10 * 1024 * 1024
# Per member of a bundle: a video may be large; a CSV, JSON or calibration is parsed in memory, so its
# limit is small (a 35-s trial's tables are well under 1 MB).
ACLPRESS_MAX_UPLOAD_BYTES = env_int("ACLPRESS_MAX_UPLOAD_MB", 4096, minimum=1) * 1024 * 1024
ACLPRESS_MAX_TABLE_BYTES = env_int("ACLPRESS_MAX_TABLE_MB", 16, minimum=1) * 1024 * 1024
ACLPRESS_MAX_UNZIPPED_BYTES = env_int("ACLPRESS_MAX_UNZIPPED_MB", 8192, minimum=1) * 1024 * 1024
# The whole request, refused from its Content-Length before a byte of the body is read.
ACLPRESS_MAX_REQUEST_BYTES = env_int("ACLPRESS_MAX_REQUEST_MB", 4096 + 64, minimum=1) * 1024 * 1024

REST_FRAMEWORK = {
    "DEFAULT_AUTHENTICATION_CLASSES": [
        "patients.api.authentication.ExpiringTokenAuthentication",
        "rest_framework.authentication.SessionAuthentication",
    ],
    "DEFAULT_PERMISSION_CLASSES": [
        "rest_framework.permissions.IsAuthenticated",
        "patients.api.permissions.ClinicRolePermission",
    ],
    "DEFAULT_PAGINATION_CLASS": "patients.api.pagination.StrictPageNumberPagination",
    "PAGE_SIZE": 50,
    "DEFAULT_FILTER_BACKENDS": [
        "django_filters.rest_framework.DjangoFilterBackend",
        "patients.api.query.StrictOrderingFilter",
        "rest_framework.filters.SearchFilter",
    ],
    "DEFAULT_SCHEMA_CLASS": "drf_spectacular.openapi.AutoSchema",
    "UNAUTHENTICATED_USER": None,
    "EXCEPTION_HANDLER": "patients.api.base.exception_handler",
    "DEFAULT_CONTENT_NEGOTIATION_CLASS": "patients.api.negotiation.StrictContentNegotiation",
    "DEFAULT_PARSER_CLASSES": [
        "patients.api.parsers.BoundedJSONParser",
        "rest_framework.parsers.FormParser",
        "rest_framework.parsers.MultiPartParser",
    ],
}
SPECTACULAR_SETTINGS = {
    "TITLE": "AclPress API",
    "VERSION": "1",
    "SERVE_INCLUDE_SCHEMA": False,
    "SWAGGER_UI_DIST": "SIDECAR",
    "SWAGGER_UI_FAVICON_HREF": "SIDECAR",
    "REDOC_DIST": "SIDECAR",
    # Patients' involved leg and trials' leg are one choice set: one enum in the schema.
    "ENUM_NAME_OVERRIDES": {"LegEnum": "patients.models.Patient.LEGS"},
    "POSTPROCESSING_HOOKS": [
        "drf_spectacular.hooks.postprocess_schema_enums",
        "patients.api.schema.add_error_responses",
    ],
}

LOGIN_URL = "/accounts/login/"
LOGIN_REDIRECT_URL = "/"
LOGOUT_REDIRECT_URL = "/accounts/login/"

# Celery: Redis where it is set; otherwise kombu's filesystem transport under var/, which needs no server.
CELERY_BROKER_URL = env_str("CELERY_BROKER_URL", "filesystem://")
if CELERY_BROKER_URL.startswith("filesystem://"):
    _broker_dir = VAR_DIR / "broker"
    for sub in ("queue", "processed", "control"):
        (_broker_dir / sub).mkdir(parents=True, exist_ok=True)
    CELERY_BROKER_TRANSPORT_OPTIONS = {
        "data_folder_in": str(_broker_dir / "queue"),
        "data_folder_out": str(_broker_dir / "queue"),
        "processed_folder": str(_broker_dir / "processed"),
        # kombu's exchange tables; without this they land in ./control of whatever the working directory is.
        "control_folder": str(_broker_dir / "control"),
        "store_processed": False,
        "polling_interval": 0.2,
    }
elif not CELERY_BROKER_URL.startswith(("redis://", "rediss://", "amqp://")):
    raise ImproperlyConfigured(
        f"CELERY_BROKER_URL must be redis://, amqp:// or filesystem://; got {CELERY_BROKER_URL!r}"
    )
else:
    # Lower numbers first: new uploads (priority 0) overtake re-processing (priority 9).
    CELERY_BROKER_TRANSPORT_OPTIONS = {"priority_steps": list(range(10)), "queue_order_strategy": "priority"}
CELERY_TASK_IGNORE_RESULT = True
CELERY_TASK_ACKS_LATE = True
CELERY_TASK_REJECT_ON_WORKER_LOST = True
CELERY_WORKER_PREFETCH_MULTIPLIER = 1
# Celery's Django fixup closes the database connection before and after every task unless this is
# set: a new PostgreSQL connection per trial, a fifth of a keypoint trial's time in the worker
# (``manage.py bench_worker``). Reused for this many tasks; Django's CONN_MAX_AGE and its check of a
# connection that errored (``close_old_connections`` at each task's start) still apply.
CELERY_DB_REUSE_MAX = 200
CELERY_TASK_ALWAYS_EAGER = env_bool("CELERY_TASK_ALWAYS_EAGER", False)
ACLPRESS_TASK_TIME_LIMIT_S = env_int("ACLPRESS_TASK_TIME_LIMIT_S", 600, minimum=10)
# A running trial beats every ACLPRESS_HEARTBEAT_S; one silent for ACLPRESS_STALE_RUN_S lost its worker.
ACLPRESS_HEARTBEAT_S = env_int("ACLPRESS_HEARTBEAT_S", 10, minimum=1)
ACLPRESS_STALE_RUN_S = env_int("ACLPRESS_STALE_RUN_S", 30, minimum=3)
if ACLPRESS_STALE_RUN_S < 3 * ACLPRESS_HEARTBEAT_S:
    # Fewer than three beats per stale interval and one slow database write marks a live run stale.
    raise ImproperlyConfigured(
        f"ACLPRESS_STALE_RUN_S ({ACLPRESS_STALE_RUN_S}) must be at least three heartbeats "
        f"(3 x ACLPRESS_HEARTBEAT_S = {3 * ACLPRESS_HEARTBEAT_S})"
    )
# A queued trial whose message went out this long ago and is still unclaimed is sent again: a broker
# that restarted empty, or a worker killed with the message in hand, lost it. With the sweep every
# ACLPRESS_SWEEP_EVERY_S, a lost message is re-sent within 45 s. A trial that merely waits in a long
# queue gets one duplicate message per interval; a worker drops a duplicate in milliseconds (the claim).
ACLPRESS_REDISPATCH_S = env_int("ACLPRESS_REDISPATCH_S", 30, minimum=1)
# Runs of one trial, since a person last queued it, before the sweeper gives up on it.
ACLPRESS_MAX_ATTEMPTS = env_int("ACLPRESS_MAX_ATTEMPTS", 3, minimum=1)
ACLPRESS_SWEEP_EVERY_S = env_int("ACLPRESS_SWEEP_EVERY_S", 15, minimum=1)
# Beat writes its schedule file after every task it sends: the file's age is its healthcheck.
CELERY_BEAT_SYNC_EVERY = 1
CELERY_BEAT_SCHEDULE = {
    "sweep-stale-runs": {"task": "sessions.dispatch.sweep_stale_runs", "schedule": float(ACLPRESS_SWEEP_EVERY_S)},
}
# Autodiscovery finds each app's ``tasks`` module; the sweeper lives beside the outbox it drains.
CELERY_IMPORTS = ["sessions.dispatch"]
# Scratch folders of uploads and runs; a folder whose process died is removed at start-up and by the sweeper.
ACLPRESS_SCRATCH_DIR = Path(env_str("ACLPRESS_SCRATCH_DIR", str(VAR_DIR / "scratch")))
# Django spools large uploads here; a web process killed mid-request leaves its file, which the
# sweeper and start-up remove once it is older than any request can last.
FILE_UPLOAD_TEMP_DIR = str(ACLPRESS_SCRATCH_DIR / "uploads")
Path(FILE_UPLOAD_TEMP_DIR).mkdir(parents=True, exist_ok=True)

LOGGING = {
    "version": 1,
    "disable_existing_loggers": False,
    "handlers": {"console": {"class": "logging.StreamHandler"}},
    "root": {"handlers": ["console"], "level": env_str("LOG_LEVEL", "INFO")},
}
