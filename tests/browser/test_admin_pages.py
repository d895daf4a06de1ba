"""The admin's pages in a real headless Chromium against a started server, used by keyboard:
a clinician created (who must then choose their own password), disabled (and so no longer let
in) and enabled again; the audit log filtered by user, action and time and exported as CSV.
A clinician sees neither page."""

import csv
import io
from pathlib import Path

import pytest
from chromium import CHROMIUM_ARGS, screenshot, until


@pytest.fixture(scope="module")
def service(start_service):
    svc = start_service("admin-pages")
    svc.user("root-admin", "admin")
    return svc


@pytest.fixture(scope="module")
def browser(service):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        yield browser
        browser.close()


def logged_in(browser, service, username, password="a-long-password"):
    """A page of a new browser context (its own session storage) after the log-in form."""
    page = browser.new_context(viewport={"width": 1100, "height": 900}, accept_downloads=True).new_page()
    page.goto(f"{service.url}/")
    page.fill("#login-username", username)
    page.fill("#login-password", password)
    page.keyboard.press("Enter")
    return page


@pytest.fixture(scope="module")
def admin_page(browser, service):
    page = logged_in(browser, service, "root-admin")
    page.wait_for_selector("#patient-table")
    return page



def shot(page, name):
    screenshot(page, f"admin-{name}")


def row_of(page, username):
    return f"#users-table tr[data-username='{username}']"


def test_an_admin_creates_a_clinician_who_chooses_their_own_password(browser, service, admin_page):
    page = admin_page
    assert page.eval_on_selector_all("#nav a", "as => as.map((a) => a.textContent)") == ["Patients", "Users", "Audit log"]
    page.click("#nav a[href='#/admin/users']")
    page.wait_for_selector(row_of(page, "root-admin"))
    page.focus("#user-username")  # the form by keyboard alone
    page.keyboard.type("x")
    page.keyboard.press("Tab")
    page.keyboard.type("first-password-1")
    page.keyboard.press("Enter")
    until(page, "document.getElementById('user-username-error').textContent.length > 0")
    assert "at least 3 characters" in page.text_content("#user-username-error")
    page.fill("#user-username", "dr-new")
    page.press("#user-password", "Enter")
    page.wait_for_selector(row_of(page, "dr-new"))
    assert page.text_content(f"{row_of(page, 'dr-new')} .state") == "active"
    assert page.text_content(f"{row_of(page, 'dr-new')} .must-change") == "yes"  # the form's default
    assert "dr-new created (clinician)" in page.text_content("#users-notice")
    assert page.text_content("#user-username-error") == ""
    shot(page, "users")

    doctor = logged_in(browser, service, "dr-new", "first-password-1")
    doctor.wait_for_selector("#password-change-form")
    doctor.fill("#newpw-new_password", "first-password-1")  # the same again: refused under its field
    doctor.fill("#newpw-repeat", "first-password-1")
    doctor.click("#change-password")
    until(doctor, "document.getElementById('newpw-new_password-error').textContent.length > 0")
    assert "must differ from the current password" in doctor.text_content("#newpw-new_password-error")
    doctor.fill("#newpw-new_password", "my-own-password-2")
    doctor.fill("#newpw-repeat", "my-own-password-2")
    doctor.click("#change-password")
    doctor.wait_for_selector("#patient-table")
    assert doctor.eval_on_selector_all("#nav a", "as => as.map((a) => a.textContent)") == ["Patients"]
    doctor.goto(f"{service.url}/#/admin/users")
    doctor.wait_for_selector("text=Only an administrator may see this page.")
    page.reload()
    page.wait_for_selector(row_of(page, "dr-new"))
    assert page.text_content(f"{row_of(page, 'dr-new')} .must-change") == "no"
    doctor.context.close()


def test_a_disabled_clinician_can_no_longer_log_in(browser, service, admin_page):
    doctor = logged_in(browser, service, "dr-new", "my-own-password-2")
    doctor.wait_for_selector("#patient-table")
    page = admin_page
    page.goto(f"{service.url}/#/admin/users")
    page.wait_for_selector(row_of(page, "dr-new"))
    page.focus(f"{row_of(page, 'dr-new')} button[aria-label='Disable dr-new']")
    page.keyboard.press("Enter")
    until(page, f"document.querySelector(\"{row_of(page, 'dr-new')} .state\").textContent === 'disabled'")
    assert page.evaluate("document.activeElement.getAttribute('aria-label')") == "Enable dr-new"  # focus kept
    shot(page, "user-disabled")

    doctor.reload()  # the session they had is refused at once: back to the log-in
    doctor.wait_for_selector("#login-form")
    refused = logged_in(browser, service, "dr-new", "my-own-password-2")
    until(refused, "document.getElementById('login-form-error').textContent.length > 0")
    assert refused.text_content("#login-form-error") == "Wrong user name or password."
    refused.context.close()

    page.keyboard.press("Enter")  # enable again, on the focused button
    until(page, f"document.querySelector(\"{row_of(page, 'dr-new')} .state\").textContent === 'active'")
    again = logged_in(browser, service, "dr-new", "my-own-password-2")
    again.wait_for_selector("#patient-table")
    again.context.close()
    doctor.context.close()


def entries(page) -> list[dict]:
    return page.evaluate("""() => [...document.querySelectorAll('#audit-table tbody tr')].map((r) => ({
        user: r.dataset.user, action: r.dataset.action, id: Number(r.dataset.id)}))""")


def test_the_audit_log_is_filtered_and_exported(browser, service, admin_page):
    page = admin_page
    page.goto(f"{service.url}/#/admin/audit")
    page.wait_for_selector("#audit-table tbody tr")
    assert len({e["user"] for e in entries(page)}) > 1
    for field in ("audit-user_id", "audit-patient_id", "audit-action", "audit-outcome", "audit-since", "audit-until"):
        assert page.text_content(f"label[for={field}]")  # every filter labelled
    page.select_option("#audit-user_id", label="dr-new")
    page.press("#audit-patient_id", "Enter")  # the form submits from the keyboard
    until(page, "[...document.querySelectorAll('#audit-table tbody tr')].every((r) => r.dataset.user === 'dr-new')")
    mine = entries(page)
    assert mine and {e["action"] for e in mine} >= {"create", "update"}  # log-ins, the password chosen
    page.select_option("#audit-action", "update")
    page.click("#audit-filter")
    until(page, "[...document.querySelectorAll('#audit-table tbody tr')].every((r) => r.dataset.action === 'update')")
    updates = entries(page)
    assert updates and len(updates) < len(mine)
    total = int(page.text_content("#audit-summary").split(" of ")[1].split(",")[0])
    assert total == len(updates)

    with page.expect_download() as download:
        page.click("#audit-export")
    rows = list(csv.DictReader(io.StringIO(Path(download.value.path()).read_text())))
    assert [int(r["id"]) for r in rows] == [e["id"] for e in updates]
    assert {(r["username"], r["action"]) for r in rows} == {("dr-new", "update")}
    shot(page, "audit")

    page.fill("#audit-since", "2099-01-01T00:00:00")  # a stretch with nothing in it
    page.click("#audit-filter")
    until(page, "document.getElementById('audit-summary').textContent === 'No entries match.'")
    page.fill("#audit-until", "2098-01-01T00:00:00")  # before its start: refused under the field
    page.click("#audit-filter")
    until(page, "document.getElementById('audit-until-error').textContent.length > 0")
    assert "until is before since" in page.text_content("#audit-until-error")
