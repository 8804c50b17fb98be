"""Identity and access for the services: who may connect to the router and what each
may publish, declare or hear.

- :mod:`services.auth.acl`: the router's access-control list (default deny, per role);
- :mod:`services.auth.certs`: a per-run certificate authority and role certificates
  (mutual TLS), made with ``cryptography``;
- :mod:`services.auth.bundle`: passwords, certificates and the Zenoh configuration
  files of the router and of every role, written readable by their owner only.
"""

from services.auth.acl import acl_config, agent_role, agent_roles, link_role, pack, roles_for
from services.auth.bundle import MANIFEST, Bundle, private_dir, write_private

__all__ = ["acl_config", "agent_role", "agent_roles", "link_role", "pack", "roles_for", "Bundle", "MANIFEST", "private_dir", "write_private"]
