"""The Celery app: configuration from Django settings (``CELERY_*``), tasks from the apps."""

import os

import cv2
from celery import Celery
from celery.signals import worker_process_init
from threadpoolctl import threadpool_limits

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "aclpress_web.settings")

app = Celery("aclpress")
app.config_from_object("django.conf:settings", namespace="CELERY")
app.autodiscover_tasks()


@worker_process_init.connect
def _one_thread_per_process(**_) -> None:
    """Pin BLAS (and OpenCV) to one thread in each pool process.

    The worker runs one trial per process; numpy's BLAS would otherwise start a thread per core
    in every process, and the processes then fight over the cores (the core alone: 57 ms a
    trial on one thread, 137 ms with two).
    """
    threadpool_limits(limits=1)
    cv2.setNumThreads(1)
