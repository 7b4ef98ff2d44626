# The Fast DDS test robot (fastdds_robot.cpp), built against Debian bookworm's
# libfastrtps-dev 2.9 and libfastcdr-dev 1.0 into build/ (ignored by git).
# The root Makefile's fastdds-robot target installs those packages and calls
# this one.
#
# gen/ holds the type support fastddsgen 2.3.0 (Debian's fastddsgen) generated
# from RosMsgs.idl, committed so that a build needs only the libraries and
# g++; `make generate` regenerates it (needs fastddsgen, which needs Java).

CXX ?= g++
CXXFLAGS ?= -O2 -std=c++17 -Wall -Wextra -Wno-unused-parameter
GEN := gen/RosMsgs.cxx gen/RosMsgsPubSubTypes.cxx
HEADERS := gen/RosMsgs.h gen/RosMsgsPubSubTypes.h

build/fastdds_robot: fastdds_robot.cpp $(GEN) $(HEADERS)
	mkdir -p build
	$(CXX) $(CXXFLAGS) -o $@ fastdds_robot.cpp $(GEN) -lfastrtps -lfastcdr -lpthread

.PHONY: generate
generate: RosMsgs.idl
	fastddsgen -replace -d gen RosMsgs.idl
