// DDS Security on the data bus, with Debian's Fast DDS (built with the security plugins): a
// certificate authority, two identities, governance and permissions documents signed by it,
// made here with openssl; cellvisord --dds --dds-profile with its identity's profile; a watcher
// with its own identity reads the cell's state, and a participant without security, on the same
// domain, sees nothing of it (authentication, access control and encryption on every topic).
#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <thread>

#include <api_harness.hpp>
#include <support/devhost.hpp>
#include <support/scratch.hpp>

#include "bus_types.hpp"

namespace {

using namespace bustest;
using apitest::Daemon;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

constexpr int kDomain = 152;  // this test's own DDS domain

fs::path cell_file() { return fs::path(CELLVISOR_SOURCE_DIR) / "tests/server/bus/bus_cell.json"; }

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

void sh(const std::string& command) {
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
}

// The CA, an identity per name (ECDSA P-256), and the signed governance and permissions.
void make_pki(const fs::path& dir, const std::vector<std::string>& names) {
  const std::string d = dir.string();
  const std::string quiet = " >/dev/null 2>&1";
  sh("cd " + d + " && openssl ecparam -name prime256v1 -genkey -noout -out ca.key" + quiet);
  sh("cd " + d +
     " && openssl req -x509 -new -key ca.key -out ca.pem -days 2 -subj '/C=DE/O=cellvisor "
     "test/CN=cellvisor test CA'" +
     quiet);
  std::string grants;
  for (const auto& n : names) {
    sh("cd " + d + " && openssl ecparam -name prime256v1 -genkey -noout -out " + n + ".key" + quiet);
    sh("cd " + d + " && openssl req -new -key " + n + ".key -out " + n +
       ".csr -subj '/C=DE/O=cellvisor test/CN=" + n + "'" + quiet);
    sh("cd " + d + " && openssl x509 -req -in " + n + ".csr -CA ca.pem -CAkey ca.key " +
       "-CAcreateserial -out " + n + ".pem -days 2" + quiet);
    grants += "<grant name=\"" + n + "\"><subject_name>CN=" + n +
              ", O=cellvisor test, C=DE</subject_name>"
              "<validity><not_before>2020-01-01T00:00:00</not_before>"
              "<not_after>2100-01-01T00:00:00</not_after></validity>"
              "<allow_rule><domains><id>" +
              std::to_string(kDomain) +
              "</id></domains><publish><topics><topic>*</topic></topics></publish>"
              "<subscribe><topics><topic>*</topic></topics></subscribe></allow_rule>"
              "<default>DENY</default></grant>";
  }
  write(dir / "permissions.xml",
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?><dds><permissions>" + grants +
            "</permissions></dds>\n");
  write(dir / "governance.xml",
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?><dds><domain_access_rules><domain_rule>"
        "<domains><id>" +
            std::to_string(kDomain) +
            "</id></domains>"
            "<allow_unauthenticated_participants>false</allow_unauthenticated_participants>"
            "<enable_join_access_control>true</enable_join_access_control>"
            "<discovery_protection_kind>ENCRYPT</discovery_protection_kind>"
            "<liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>"
            "<rtps_protection_kind>ENCRYPT</rtps_protection_kind>"
            "<topic_access_rules><topic_rule><topic_expression>*</topic_expression>"
            "<enable_discovery_protection>true</enable_discovery_protection>"
            "<enable_liveliness_protection>true</enable_liveliness_protection>"
            "<enable_read_access_control>true</enable_read_access_control>"
            "<enable_write_access_control>true</enable_write_access_control>"
            "<metadata_protection_kind>ENCRYPT</metadata_protection_kind>"
            "<data_protection_kind>ENCRYPT</data_protection_kind>"
            "</topic_rule></topic_access_rules></domain_rule></domain_access_rules></dds>\n");
  for (const char* doc : {"governance", "permissions"})
    sh("cd " + d + " && openssl smime -sign -in " + doc + ".xml -text -out " + doc +
       ".p7s -signer ca.pem -inkey ca.key" + quiet);
}

// A Fast DDS XML profiles file whose default participant profile is `name`'s secure identity.
fs::path profile(const fs::path& dir, const std::string& name) {
  auto prop = [](const std::string& n, const std::string& v) {
    return "<property><name>" + n + "</name><value>" + v + "</value></property>";
  };
  const std::string f = "file://" + dir.string() + "/";
  const fs::path p = dir / (name + ".xml");
  write(p,
        "<?xml version=\"1.0\" encoding=\"UTF-8\" ?>"
        "<dds xmlns=\"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles\"><profiles>"
        "<participant profile_name=\"" +
            name +
            "\" is_default_profile=\"true\"><rtps><propertiesPolicy><properties>" +
            prop("dds.sec.auth.plugin", "builtin.PKI-DH") +
            prop("dds.sec.auth.builtin.PKI-DH.identity_ca", f + "ca.pem") +
            prop("dds.sec.auth.builtin.PKI-DH.identity_certificate", f + name + ".pem") +
            prop("dds.sec.auth.builtin.PKI-DH.private_key", f + name + ".key") +
            prop("dds.sec.access.plugin", "builtin.Access-Permissions") +
            prop("dds.sec.access.builtin.Access-Permissions.permissions_ca", f + "ca.pem") +
            prop("dds.sec.access.builtin.Access-Permissions.governance", f + "governance.p7s") +
            prop("dds.sec.access.builtin.Access-Permissions.permissions", f + "permissions.p7s") +
            prop("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC") +
            "</properties></propertiesPolicy></rtps></participant></profiles></dds>\n");
  return p;
}

TEST(CellBusSecurity, OnlyAnAuthenticatedPermittedParticipantReadsTheCell) {
  struct CleanShm {
    ~CleanShm() { cellvisor::test::clean_dds_shm(); }
  } clean_at_end;
  if (std::system("command -v openssl >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "openssl is not installed (scripts/setup.sh --tests installs it)";
  cellvisor::test::Scratch scratch("cellvisor-dds-security");
  ASSERT_NO_FATAL_FAILURE(make_pki(scratch.dir, {"cellvisord", "watcher"}));

  Daemon d({"--dds", "--dds-domain", std::to_string(kDomain), "--dds-profile",
            profile(scratch.dir, "cellvisord").string()},
           true, true, cell_file());

  const auto cell_type = cell_state_type();
  // The watcher's own identity, as a program takes it: its profile as the default.
  ASSERT_EQ(fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(
                profile(scratch.dir, "watcher").string()),
            types::ReturnCode_t::RETCODE_OK);
  Subscriber secure(kDomain);
  auto* reader = secure.read("rt/bus_test_cell/state", cell_type, true);
  ASSERT_TRUE(reader);
  const auto seen = states(secure, reader, cell_type, 20s, "Idle");
  ASSERT_FALSE(seen.empty()) << "the authenticated watcher read no state\n" << d.stderr_text();
  EXPECT_EQ(seen.back(), "Idle");

  // Without security, on the same domain: nothing, not even the transient-local state.
  {
    Subscriber plain(kDomain, fdds::DomainParticipantQos());
    auto* open_reader = plain.read("rt/bus_test_cell/state", cell_type, true);
    ASSERT_TRUE(open_reader);
    // The bus is up (the watcher read it); discovery takes well under a second here, and an
    // open bus answers a late joiner at once (cell_bus_test).
    EXPECT_TRUE(states(plain, open_reader, cell_type, 3s).empty())
        << "a participant without security read the cell's state";
  }
}

}  // namespace
