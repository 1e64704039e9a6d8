# "Full weight transfer" (thesis § 4.4.1): the classifier row of which source class initialises
# each target class. Source: a PASCAL VOC 2012 model (21 classes, VOC's own names). Target classes
# missing here (ground, marker) keep their random initialisation.
source_classes: [background, aeroplane, bicycle, bird, boat, bottle, bus, car, cat, chair, cow,
                 diningtable, dog, horse, motorbike, person, pottedplant, sheep, sofa, train,
                 tvmonitor]
map:
  person: person
  void: background
  pallet: diningtable
  forklift: car
