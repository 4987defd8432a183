// The file that keeps the edge node's bdSeq across restarts: written atomically, read back, and every
// way it can be missing, corrupt or unwritable reported as an error text, never thrown.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "hbeam/daemon/mqtt_edge_node.hpp"
#include "test_support.hpp"

namespace hbeam::daemon {
namespace {

using test::TempDir;

std::string contents(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void write(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

TEST(MqttBdSeqFile, LivesBesideTheRecordAndNotForARecordInMemory) {
  EXPECT_EQ(bd_seq_file_for("/var/lib/hbeam/hbeam.db"), "/var/lib/hbeam/hbeam.db.bdseq");
  EXPECT_EQ(bd_seq_file_for("hbeam.db"), "hbeam.db.bdseq");
  EXPECT_EQ(bd_seq_file_for(":memory:"), "");
  EXPECT_EQ(bd_seq_file_for(""), "");
}

TEST(MqttBdSeqFile, SavedAtomicallyAndReadBack) {
  TempDir dir;
  const std::string path = dir.file("record.db.bdseq");
  const StoredBdSeq none = load_bd_seq(path);  // a first start: no value, no error
  EXPECT_FALSE(none.last);
  EXPECT_EQ(none.error, "");
  for (const std::uint64_t v : {0U, 17U, 255U}) {
    ASSERT_EQ(save_bd_seq(path, v), "");
    EXPECT_EQ(contents(path), std::to_string(v) + "\n");
    const StoredBdSeq got = load_bd_seq(path);
    EXPECT_EQ(got.error, "");
    ASSERT_TRUE(got.last);
    EXPECT_EQ(*got.last, v);
  }
  ASSERT_EQ(save_bd_seq(path, 256 + 3), "");  // kept mod 256
  EXPECT_EQ(load_bd_seq(path).last, 3);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  struct stat st {};
  ASSERT_EQ(::stat(path.c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600U);
}

TEST(MqttBdSeqFile, ACorruptFileIsAnErrorNamingIt) {
  TempDir dir;
  const std::string path = dir.file("record.db.bdseq");
  for (const std::string& text : std::vector<std::string>{"", "\n", "abc\n", "256\n", "-1\n", "12 13\n", "7\n\n", "0x10\n",
                                 "99999999999999999999\n", std::string("4\0", 2)}) {
    SCOPED_TRACE(text);
    write(path, text);
    const StoredBdSeq got = load_bd_seq(path);
    EXPECT_FALSE(got.last);
    EXPECT_NE(got.error.find("corrupt"), std::string::npos) << got.error;
    EXPECT_NE(got.error.find(path), std::string::npos) << got.error;
  }
  write(path, "42");  // no newline: still a number
  EXPECT_EQ(load_bd_seq(path).last, 42);
}

TEST(MqttBdSeqFile, ADirectoryASymlinkOrAnUnwritableFolderIsAnErrorNotAThrow) {
  TempDir dir;
  // A directory where the file should be: neither read nor replaced.
  const std::string as_dir = dir.file("a.db.bdseq");
  std::filesystem::create_directory(as_dir);
  EXPECT_NE(load_bd_seq(as_dir).error.find("not a regular file"), std::string::npos) << load_bd_seq(as_dir).error;
  const std::string over_dir = save_bd_seq(as_dir, 1);
  EXPECT_NE(over_dir.find("cannot rename"), std::string::npos) << over_dir;
  EXPECT_FALSE(std::filesystem::exists(as_dir + ".tmp"));
  // A symbolic link is not followed.
  const std::string link = dir.file("b.db.bdseq");
  write(dir.file("elsewhere"), "5\n");
  std::filesystem::create_symlink(dir.file("elsewhere"), link);
  EXPECT_NE(load_bd_seq(link).error.find("cannot open"), std::string::npos) << load_bd_seq(link).error;
  // A folder that cannot be written (a file where the folder should be: refused even to root).
  write(dir.file("not-a-folder"), "x");
  const std::string unwritable = dir.file("not-a-folder") + "/record.db.bdseq";
  const std::string error = save_bd_seq(unwritable, 1);
  EXPECT_NE(error.find("cannot create"), std::string::npos) << error;
  EXPECT_NE(error.find(unwritable), std::string::npos) << error;
  EXPECT_NE(load_bd_seq(unwritable).error, "");  // not there, and not simply missing either
}

}  // namespace
}  // namespace hbeam::daemon
