"""Create the S3 bucket trial files go to, if it does not exist (docker-compose's one-shot ``buckets``).

Through the same settings the web and the workers use (django-storages' client), so it works
against any S3 server: AWS, MinIO, or moto's server in the tests.
"""

from __future__ import annotations

from botocore.exceptions import ClientError
from django.core.files.storage import default_storage
from django.core.management.base import BaseCommand, CommandError


class Command(BaseCommand):
    help = "Create AWS_STORAGE_BUCKET_NAME on the configured S3 server unless it exists."

    def handle(self, *args, **options):
        if not hasattr(default_storage, "bucket"):
            raise CommandError("the default storage is not S3: set AWS_STORAGE_BUCKET_NAME")
        bucket = default_storage.bucket
        try:
            bucket.meta.client.head_bucket(Bucket=bucket.name)
        except ClientError as exc:
            if exc.response.get("Error", {}).get("Code") not in ("404", "NoSuchBucket"):
                raise CommandError(f"bucket {bucket.name!r}: {exc}") from exc
            bucket.create()
            self.stdout.write(f"created bucket {bucket.name}")
            return
        self.stdout.write(f"bucket {bucket.name} exists")
