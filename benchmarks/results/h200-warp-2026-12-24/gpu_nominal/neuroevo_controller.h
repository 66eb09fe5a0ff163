// neuroevo_controller.h: the runtime of every C++ controller exported by neuroevo
// (neuroevo.core.cpp.save_cpp writes these same bytes beside each generated .cpp).
// C++11, no dependencies beyond <cmath>.
//
// A generated controller file (e.g. ers7_cpu.cpp) holds only that controller's data,
// two arrays, and names its class and the C ABI:
//
//   #include "neuroevo_controller.h"
//   static const int Ers7Controller_int[...] = {...};
//   static const double Ers7Controller_real[...] = {...};
//   class Ers7Controller : public neuroevo::Controller<N, S, I, O> { public:
//     Ers7Controller() : Controller(Ers7Controller_int, Ers7Controller_real) {} };
//   NEUROEVO_C_ABI(Ers7Controller)
//
// with N neurons, S synapses, I sensors (inputs) and O actuators (outputs). Its header
// comment lists which input index is which sensor (with scale and offset), which output
// is which actuator, and the neurons. Compile that file as a translation unit (it finds
// this header in its own folder), or include it once in a C++ file of yours.
//
// The data arrays, in this order (the offsets follow from N, S, I, O):
//   ints:  is_input[N] (1: input neuron), syn_from[S], syn_to[S] (the synapse list),
//          input_neuron[I], output_neuron[O]
//   reals: update_hz, bias[N], initial_activation[N], syn_weight[S],
//          input_scale[I], input_offset[I], output_scale[O], output_offset[O]
//
// One tick: (1) a[input_neuron[k]] = input_scale[k] * sensors[k] + input_offset[k];
// (2) o = a (input neurons), tanh(a) (the others); (3) a[i] = bias[i] + sum of
// syn_weight * o[syn_from] over the synapses into i, for non-input neurons (synchronous);
// (4) ctrl[k] = output_offset[k] + output_scale[k] * tanh(a[output_neuron[k]]).
// Internal state is double precision.
#ifndef NEUROEVO_CONTROLLER_H_
#define NEUROEVO_CONTROLLER_H_

#include <cmath>

namespace neuroevo {

template <int N, int S, int I, int O>
class Controller {
 public:
  static const int kNumNeurons = N;
  static const int kNumSynapses = S;
  static const int kNumSensors = I;
  static const int kNumActuators = O;

  // ints, reals: the controller's data arrays (layout above; not copied, they must
  // outlive the instance: the generated file's are static).
  Controller(const int* ints, const double* reals) : ints_(ints), reals_(reals) {
    reset();
  }

  // The rate tick() is to be called at (Hz).
  double update_hz() const { return reals_[0]; }

  // Activations back to the initial activation.
  void reset() {
    for (int i = 0; i < N; ++i) a_[i] = reals_[1 + N + i];
  }

  // One control tick. sensors: kNumSensors values in the order of the controller
  // file's input list (ERS-7: joint angles in rad); ctrl: receives kNumActuators
  // set points in the order of its output list (servo set points in rad).
  void tick(const double* sensors, double* ctrl) {
    const int* is_input = ints_;
    const int* syn_from = ints_ + N;
    const int* syn_to = syn_from + S;
    const int* input_neuron = syn_to + S;
    const int* output_neuron = input_neuron + I;
    const double* bias = reals_ + 1;
    const double* syn_weight = bias + 2 * N;
    const double* input_scale = syn_weight + S;
    const double* input_offset = input_scale + I;
    const double* output_scale = input_offset + I;
    const double* output_offset = output_scale + O;
    for (int k = 0; k < I; ++k)
      a_[input_neuron[k]] = input_scale[k] * sensors[k] + input_offset[k];
    for (int i = 0; i < N; ++i) o_[i] = is_input[i] ? a_[i] : std::tanh(a_[i]);
    for (int i = 0; i < N; ++i) if (!is_input[i]) a_[i] = bias[i];
    for (int s = 0; s < S; ++s) a_[syn_to[s]] += syn_weight[s] * o_[syn_from[s]];
    for (int k = 0; k < O; ++k)
      ctrl[k] = output_offset[k] + output_scale[k] * std::tanh(a_[output_neuron[k]]);
  }

  // The same tick with float I/O (the state stays double).
  void tick(const float* sensors, float* ctrl) {
    double s[I + 1], c[O + 1];
    for (int k = 0; k < I; ++k) s[k] = sensors[k];
    tick(s, c);
    for (int k = 0; k < O; ++k) ctrl[k] = static_cast<float>(c[k]);
  }

  // Current activations (kNumNeurons values, after the last tick).
  const double* activation() const { return a_; }

 private:
  const int* ints_;
  const double* reals_;
  double a_[N + 1];
  double o_[N + 1];
};

}  // namespace neuroevo

#endif  // NEUROEVO_CONTROLLER_H_

// ---- C ABI ----------------------------------------------------------------------------
// NEUROEVO_C_ABI(Class) defines the fixed C interface of every exported controller,
// backed by ONE static instance of Class; declare it on the calling side (C, or any
// language with a C FFI) as
//   void neuroevo_reset(void);
//   void neuroevo_step(const double* inputs, double* outputs);
// neuroevo_reset(): activations back to the initial activation (call before the first
//   step; the instance also starts there).
// neuroevo_step(inputs, outputs): one control tick, at the controller's update rate;
//   inputs: kNumSensors doubles in the order of the controller file's input list,
//   outputs: kNumActuators doubles written, in the order of its output list.
// Define NEUROEVO_NO_C_ABI before including a controller file (or pass
// -DNEUROEVO_NO_C_ABI) to leave these two out, e.g. when the file is included in several
// translation units or two controllers share one program. This part is read again at
// each inclusion, so the switch applies to the controller file that includes it next.
#undef NEUROEVO_C_ABI
#ifdef NEUROEVO_NO_C_ABI
#define NEUROEVO_C_ABI(Class)
#else
#define NEUROEVO_C_ABI(Class)                                                      \
  namespace {                                                                      \
  Class neuroevo_c_abi_instance_;                                                  \
  }                                                                                \
  extern "C" void neuroevo_reset(void) { neuroevo_c_abi_instance_.reset(); }       \
  extern "C" void neuroevo_step(const double* inputs, double* outputs) {           \
    neuroevo_c_abi_instance_.tick(inputs, outputs);                                \
  }
#endif  // NEUROEVO_NO_C_ABI
