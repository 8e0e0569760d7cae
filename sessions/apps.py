from django.apps import AppConfig


class RehabSessionsConfig(AppConfig):
    # Django's own django.contrib.sessions (needed for logins) already has the label "sessions".
    name = "sessions"
    label = "rehab_sessions"
    verbose_name = "Sessions and trials"
