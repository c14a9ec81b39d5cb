#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "clients/import/getsensordata.hpp"

namespace wi = wikaf::import;

namespace {

const char* kHeader =
    "% LogFile created by the 'GetSensorData' App for Android.\n"
    "% Date of creation: Wed Jun 14 10:00:58 GMT+02:00 2023\n"
    "% Version 2.21 July 2021\n"
    "%\n"
    "% Phone used for this logfile:\n"
    "% Manufacturer:            \tsamsung\n"
    "% Model:                   \tSM-A520F\n"
    "% API Android version:     \t26\n"
    "% Android version Release: \t8.0.0\n"
    "% GNSS/GPS data:      \t'GNSS;AppTimestamp(s);SensorTimeStamp(s);Latit(deg);Long(deg)'\n"
    "% Magnetometer data:  \t'MAGN;AppTimestamp(s);SensorTimestamp(s);Mag_X(uT);;Mag_Y(uT)'\n";

}  // namespace

TEST(GetSensorData, ParsesHeaderAndAllTypes) {
  std::string text = std::string(kHeader) +
                     "\n"
                     "MAGN;0.0527;65093.5402;-2.10000;-34.14000;-45.42000;0\n"
                     "GYRO;0.0536;65093.5461;-0.78496;-0.53878;0.09835;3\n"
                     "ACCE;0.0540;65093.5470;0.5;4.9;8.1;3\n"
                     "AHRS;0.0547;65093.5471;49.975651;11.576796;-16.530445;0.42904782;0.03004867;-0.08747417;3\n"
                     "PRES;0.0600;65093.6000;980.0779;3\n"
                     "GNSS;0.9633;1686729678.0000;49.461269;11.111049;346.000;79.500;9.0;0.1;22;19\n"
                     "POSI;61.4235;1;49.461316433032;11.110964442580;-2;100\n"
                     "WIFI;0.651;65094.18;SSID2023_0001;20:23:00:00:00:01;2437;-60\n"
                     "BLE4;2.8313;iBeacon;BE:AC:20:23:00:01;-90;0;1;1;11111111-1111-BEAC-2023-111111111111\n";
  wi::SensorLog log = wi::parse_getsensordata(text);
  EXPECT_EQ(log.phone.manufacturer, "samsung");
  EXPECT_EQ(log.phone.model, "SM-A520F");
  EXPECT_EQ(log.phone.api_level, "26");
  EXPECT_EQ(log.phone.android_release, "8.0.0");
  EXPECT_EQ(log.phone.creation_date, "Wed Jun 14 10:00:58 GMT+02:00 2023");
  EXPECT_EQ(log.phone.app_version, "Version 2.21 July 2021");
  ASSERT_EQ(log.mag.size(), 1u);
  EXPECT_DOUBLE_EQ(log.mag[0].field_ut[1], -34.14);
  EXPECT_DOUBLE_EQ(log.mag[0].sensor_t_s, 65093.5402);
  ASSERT_EQ(log.gyro.size(), 1u);
  EXPECT_EQ(log.gyro[0].accuracy, 3);
  ASSERT_EQ(log.accel.size(), 1u);
  EXPECT_DOUBLE_EQ(log.accel[0].accel_mps2[2], 8.1);
  ASSERT_EQ(log.ahrs.size(), 1u);
  EXPECT_DOUBLE_EQ(log.ahrs[0].yaw_z_deg, -16.530445);
  EXPECT_DOUBLE_EQ(log.ahrs[0].quat_xyz[2], -0.08747417);
  ASSERT_EQ(log.pressure.size(), 1u);
  EXPECT_DOUBLE_EQ(log.pressure[0].pressure_hpa, 980.0779);
  ASSERT_EQ(log.gnss.size(), 1u);
  EXPECT_DOUBLE_EQ(log.gnss[0].lat_deg, 49.461269);
  EXPECT_DOUBLE_EQ(log.gnss[0].accuracy_m, 9.0);
  EXPECT_EQ(log.gnss[0].satellites_in_view, 22);
  EXPECT_EQ(log.gnss[0].satellites_in_use, 19);
  ASSERT_EQ(log.landmarks.size(), 1u);
  EXPECT_EQ(log.landmarks[0].floor, -2);
  EXPECT_EQ(log.landmarks[0].building, 100);
  EXPECT_EQ(log.landmarks[0].counter, 1);
  EXPECT_EQ(log.malformed_lines, 0u);
  EXPECT_EQ(log.unknown_type_lines, 0u);
  EXPECT_EQ(log.blank_lines, 1u);
  EXPECT_EQ(log.type_counts["WIFI"], 1u);
  EXPECT_DOUBLE_EQ(log.first_t_s, 0.0527);
  EXPECT_DOUBLE_EQ(log.last_t_s, 61.4235);
}

TEST(GetSensorData, DeduplicatesIdenticalConsecutiveGnssLines) {
  std::string text =
      "GNSS;0.9633;1686729678.0000;49.461269;11.111049;346.000;79.500;9.0;0.1;22;19\n"
      "ACCE;0.9700;65093.5470;0.5;4.9;8.1;3\n"
      "GNSS;0.9732;1686729678.0000;49.461269;11.111049;346.000;79.500;9.0;0.1;22;19\n"
      "GNSS;1.9308;1686729679.0000;49.461268;11.111051;346.000;0.000;9.0;0.0;23;21\n"
      "GNSS;1.9541;1686729679.0000;49.461268;11.111051;346.000;0.000;9.0;0.0;23;21\n"
      // same position, later fix: not a duplicate
      "GNSS;2.9000;1686729680.0000;49.461268;11.111051;346.000;0.000;9.0;0.0;23;21\n"
      // no satellites in use: kept, marked by satellites_in_use = 0
      "GNSS;17.7690;1686814721.6580;49.461138;11.111018;363.400;0.000;14.3;0.0;0;0\n"
      "GNSS;17.7749;1686814721.6580;49.461138;11.111018;363.400;0.000;14.3;0.0;0;0\n";
  wi::SensorLog log = wi::parse_getsensordata(text);
  ASSERT_EQ(log.gnss.size(), 4u);
  EXPECT_EQ(log.duplicate_gnss_lines, 3u);
  EXPECT_DOUBLE_EQ(log.gnss[0].app_t_s, 0.9633);  // the first copy is kept
  EXPECT_DOUBLE_EQ(log.gnss[1].app_t_s, 1.9308);
  EXPECT_DOUBLE_EQ(log.gnss[2].utc_s, 1686729680.0);
  EXPECT_EQ(log.gnss[3].satellites_in_use, 0);
  EXPECT_DOUBLE_EQ(log.gnss[3].accuracy_m, 14.3);

  wi::ParseOptions keep_all;
  keep_all.deduplicate_gnss = false;
  EXPECT_EQ(wi::parse_getsensordata(text, keep_all).gnss.size(), 7u);
}

TEST(GetSensorData, ToleratesCrlfBlankUnknownAndMalformedLines) {
  std::string text =
      "% header\r\n"
      "\r\n"
      "ACCE;0.02;100.02;0.1;0.2;9.8;3\r\n"                           // line 3: fine
      "ACCE;0.04;100.04;0.1;0.2\r\n"                                 // line 4: too few fields
      "ACCE;0.06;100.06;0.1;abc;9.8;3\r\n"                           // line 5: not a number
      "XYZW;1;2;3\r\n"                                               // line 6: unknown type
      "   \r\n"                                                      // line 7: blank
      "ACCE;0,08;100.08;0.1;0.2;9.8;3\r\n"                           // line 8: decimal comma is not a number
      "PRES;0.10;100.10;nan;3\r\n"                                   // line 9: not finite
      "GNSS;1.0;1686729678.0;95.0;11.0;346.0;0.0;9.0;0.0;22;19\r\n"  // line 10: latitude > 90
      "POSI;61.4235;1;49.46;11.11;0;100\r\n"                         // line 11: fine
      ";;;\r\n"                                                      // line 12: empty tag -> unknown
      "ACCE;0.12;100.12;0.1;0.2;9.8;3";                              // line 13: no final newline, fine
  wi::SensorLog log = wi::parse_getsensordata(text);
  EXPECT_EQ(log.accel.size(), 2u);
  EXPECT_EQ(log.landmarks.size(), 1u);
  EXPECT_EQ(log.pressure.size(), 0u);
  EXPECT_EQ(log.gnss.size(), 0u);
  EXPECT_EQ(log.malformed_lines, 5u);
  EXPECT_EQ(log.unknown_type_lines, 2u);
  EXPECT_EQ(log.blank_lines, 2u);
  EXPECT_EQ(log.line_count, 13u);
  ASSERT_EQ(log.issues.size(), 5u);
  EXPECT_EQ(log.issues[0].line, 4u);
  EXPECT_EQ(log.issues[0].type, "ACCE");
  EXPECT_EQ(log.issues[1].line, 5u);
  EXPECT_NE(log.issues[1].message.find("abc"), std::string::npos);
  EXPECT_EQ(log.issues[2].line, 8u);
  EXPECT_EQ(log.issues[3].line, 9u);
  EXPECT_EQ(log.issues[3].type, "PRES");
  EXPECT_EQ(log.issues[4].line, 10u);
}

TEST(GetSensorData, KeepsOnlyTheFirstIssuesButCountsAll) {
  std::string text;
  for (int i = 0; i < 50; ++i) text += "ACCE;x\n";
  wi::ParseOptions options;
  options.max_issues_kept = 10;
  wi::SensorLog log = wi::parse_getsensordata(text, options);
  EXPECT_EQ(log.malformed_lines, 50u);
  EXPECT_EQ(log.issues.size(), 10u);
}

TEST(GetSensorData, GarbageNeverCrashes) {
  std::string text;
  unsigned state = 12345;
  const char alphabet[] = "ACEGMNOPRSIY;;;;.-0123456789 \r\n\n%e+";
  for (int i = 0; i < 20000; ++i) {
    state = state * 1103515245u + 12345u;
    text += alphabet[(state >> 16) % (sizeof(alphabet) - 1)];
  }
  wi::SensorLog log = wi::parse_getsensordata(text);
  EXPECT_GT(log.line_count, 0u);
  EXPECT_TRUE(wi::parse_getsensordata("").accel.empty());
  EXPECT_TRUE(wi::parse_getsensordata(";").accel.empty());
}

TEST(GetSensorData, NumberParsing) {
  EXPECT_EQ(wi::parse_double("1.5"), 1.5);
  EXPECT_EQ(wi::parse_double(" -0.25 "), -0.25);
  EXPECT_EQ(wi::parse_double("+3"), 3.0);
  EXPECT_EQ(wi::parse_double("1e3"), 1000.0);
  EXPECT_FALSE(wi::parse_double("1,5"));
  EXPECT_FALSE(wi::parse_double(""));
  EXPECT_FALSE(wi::parse_double("inf"));
  EXPECT_FALSE(wi::parse_double("1.5x"));
  EXPECT_EQ(wi::parse_integer("19"), 19);
  EXPECT_FALSE(wi::parse_integer("1.5"));
}

TEST(GetSensorData, LoadsFromFileAndReportsMissingFile) {
  auto path = std::filesystem::temp_directory_path() / "wikaf_test_gsd_load.txt";
  {
    std::ofstream out(path, std::ios::binary);
    out << kHeader << "PRES;0.1;1.1;980.5;3\n";
  }
  std::string error;
  auto log = wi::load_getsensordata(path, {}, &error);
  ASSERT_TRUE(log);
  EXPECT_EQ(log->pressure.size(), 1u);
  std::filesystem::remove(path);
  auto missing = wi::load_getsensordata(path, {}, &error);
  EXPECT_FALSE(missing);
  EXPECT_NE(error.find("cannot open"), std::string::npos);
}

// Found by fuzzing: an AppTimestamp of about 4e100 made the adapter's epoch loop spin forever
// (k += 1 no longer changes k). Such a line is now malformed, with a reason.
TEST(GetSensorData, ImplausibleAppTimestampIsAMalformedLine) {
  const auto log = wikaf::import::parse_getsensordata(
      "GYRO;-4444444444444444444444444444444444444444444444444444444444444444444444444444444444444444440;1.0;0;0;0;3\n"
      "GYRO;0.5;1.0;0;0;0;3\n");
  EXPECT_EQ(log.malformed_lines, 1u);
  ASSERT_EQ(log.gyro.size(), 1u);
  EXPECT_DOUBLE_EQ(log.first_t_s, 0.5);
  ASSERT_FALSE(log.issues.empty());
  EXPECT_NE(log.issues[0].message.find("AppTimestamp"), std::string::npos);
}
