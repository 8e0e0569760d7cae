"""Roles: therapists record and view; clinic admins also manage machines, settings and deletions.

A viewset lists its admin-only actions in ``admin_actions``. Objects of another clinic never
reach this check (they are outside the queryset: 404); a therapist asking for an admin's action
on their own clinic's object gets 403, since the object's existence is no secret to them.
"""

from __future__ import annotations

from rest_framework.permissions import BasePermission

from patients.models import admin_clinic_ids


class ClinicRolePermission(BasePermission):
    message = "only a clinic admin may do this"

    def has_permission(self, request, view) -> bool:
        if getattr(view, "action", None) == "create" and "create" in getattr(view, "admin_actions", ()):
            return bool(admin_clinic_ids(request.user))
        return True

    def has_object_permission(self, request, view, obj) -> bool:
        if getattr(view, "action", None) not in getattr(view, "admin_actions", ()):
            return True
        return type(obj).objects.administered_by(request.user).filter(pk=obj.pk).exists()
