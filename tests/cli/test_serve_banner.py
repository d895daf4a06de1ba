"""What ``acldss serve`` prints as it starts is true: each address it names on the app's
listener answers there (it once sent readers to /docs, a page the app does not serve)."""

import re

import pytest
from in_process import in_process

ADDRESS = re.compile(r"http://[^\s,;()]+")


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    yield from in_process(tmp_path_factory.mktemp("banner"))


def test_the_addresses_serve_prints_answer(service, tmp_path):
    from acldss.cli import serve_banner

    port, viewer_port = (int(u.rsplit(":", 1)[1]) for u in (service.url, service.viewer_url))
    banner = serve_banner("127.0.0.1", port, viewer_port, 1, tmp_path)
    app = [a for a in ADDRESS.findall(banner) if a.startswith(service.url)]
    web_app, api, openapi = app  # the viewers' address is a template (<token>), on the other listener
    anonymous = service.client()
    assert anonymous.get(web_app).status_code == 200
    assert api == f"{service.url}/api/v1"
    assert f"OpenAPI document at {openapi}" in banner
    document = anonymous.get(openapi)
    assert document.status_code == 200, openapi
    assert document.json()["openapi"].startswith("3.") and "/api/v1/patients" in document.json()["paths"]
