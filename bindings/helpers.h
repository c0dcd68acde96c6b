// Shared binding helpers: options exposed like dataclasses (keyword construction, repr, todict /
// mergefrom, nested options from dicts) and enums that accept their string names.
#pragma once

#include <string>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include "g3ar/core/error.h"

namespace g3ar::bindings {

namespace py = pybind11;

// Names of the data properties of a bound class (def_readwrite / def_property).
inline py::list PropertyNames(const py::handle& cls) {
  py::list names;
  const py::object property_type = py::module_::import("builtins").attr("property");
  for (const py::handle name : py::module_::import("builtins").attr("dir")(cls)) {
    const std::string text = py::str(name);
    if (text.rfind("_", 0) == 0) continue;
    if (py::isinstance(cls.attr(name), property_type)) names.append(name);
  }
  return names;
}

// Adds keyword construction, __repr__, todict(), mergefrom(dict) and copy support.
template <typename T, typename... Options>
void MakeDataclass(py::class_<T, Options...>& cls) {
  const py::handle cls_handle = cls;
  cls.def("mergefrom",
          [cls_handle](py::object self, const py::dict& values) {
            const py::list names = PropertyNames(cls_handle);
            for (const auto& [key, value] : values) {
              if (!names.contains(key)) {
                throw py::type_error(std::string(py::str(cls_handle.attr("__name__"))) +
                                     " has no option '" + std::string(py::str(key)) + "'");
              }
              py::object current = self.attr(key);
              if (py::isinstance<py::dict>(value) && py::hasattr(current, "mergefrom")) {
                current.attr("mergefrom")(value);
                py::setattr(self, key, current);
              } else {
                py::setattr(self, key, value);
              }
            }
          },
          py::arg("values"), "Sets the options named in a dict (nested options accept dicts).");
  cls.def(py::init([cls_handle](const py::kwargs& kwargs) {
            py::object self = cls_handle();
            self.attr("mergefrom")(py::dict(kwargs));
            return self.cast<T>();
          }),
          "Options as keywords; unknown names raise TypeError.");
  cls.def("todict", [cls_handle](const py::object& self) {
    py::dict out;
    for (const py::handle name : PropertyNames(cls_handle)) {
      py::object value = self.attr(name);
      if (py::hasattr(value, "todict")) value = value.attr("todict")();
      out[name] = value;
    }
    return out;
  });
  cls.def("__repr__", [cls_handle](const py::object& self) {
    std::string text = std::string(py::str(cls_handle.attr("__name__"))) + "(";
    bool first = true;
    for (const py::handle name : PropertyNames(cls_handle)) {
      text += (first ? "" : ", ") + std::string(py::str(name)) + "=" +
              std::string(py::repr(self.attr(name)));
      first = false;
    }
    return text + ")";
  });
  cls.def("__copy__", [](const T& self) { return T(self); });
  cls.def("__deepcopy__", [](const T& self, const py::dict&) { return T(self); }, py::arg("memo"));
  cls.def("__eq__", [](const py::object& a, const py::object& b) {
    return py::type::of(a).is(py::type::of(b)) && a.attr("todict")().equal(b.attr("todict")());
  });
}

// Lets an enum be given by its string name wherever it is expected.
template <typename Enum>
void AcceptStringNames(py::enum_<Enum>& enum_class, Enum (*from_name)(const std::string&),
                       const char* (*to_name)(Enum)) {
  enum_class.def(py::init([from_name](const std::string& name) { return from_name(name); }));
  enum_class.def_property_readonly("label", [to_name](Enum value) { return std::string(to_name(value)); });
  py::implicitly_convertible<std::string, Enum>();
}

}  // namespace g3ar::bindings
