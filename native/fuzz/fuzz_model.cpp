// libFuzzer target: any bytes as a model file (.tsmm), as given and with the checksum fixed up
// so mutations reach the header and array checks. A model that loads is then used the way the
// add-on uses one (basis at the template points, Eq. 2), since a model file is data that must
// never crash its user.
#include <cstddef>
#include <cstdint>
#include <string>

#include "model_checksum.h"
#include "tsplinemm/core/error.h"
#include "tsplinemm/model/model_file.h"
#include "tsplinemm/spline/basis.h"

namespace {

void load_and_use(const std::string& bytes) {
  try {
    const tsplinemm::model::Model model = tsplinemm::model::parse_model(bytes, "fuzz.tsmm");
    const tsplinemm::spline::Basis basis(model.tmesh);
    const Eigen::MatrixX3d points =
        model.control_points_for(Eigen::VectorXd::Ones(model.identity_modes()),
                                 Eigen::VectorXd::Ones(model.expression_modes()));
    tsplinemm::spline::evaluate(basis.matrix(model.template_params), points);
  } catch (const tsplinemm::Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  load_and_use(bytes);
  load_and_use(tsplinemm::fuzz::with_model_checksum(bytes));
  return 0;
}
